"""A crowd training session at N = 5 against a one-pedestrian session of the same size, one thread.

Issue 28's target: a crowd session at N = 5 takes at most 2x a one-pedestrian session of the same size.
Three sessions of ``--size`` (cycles x episodes x training steps; by default 10 x 256 x 100, a quarter of the
crowd study's 40 cycles with the same work per cycle), the crowd study's settings (``labrvo`` pedestrians,
dt = 0.2 s, the horizon label, lambda_v from -500 to 200: :mod:`pipelines.crowd_common`), seed 100:

- ``single``: the default estimator (LSTM ensemble) with one pedestrian;
- ``flat``: the same estimator on a crowd of 5 (the whole observation, 32 floats);
- ``deepset``: :mod:`safenav.agent.estimators.deepset` on a crowd of 5 (the crowd study's design).

Each is run ``--repeats`` times, interleaved so that machine noise hits all alike; the figures are medians of
wall and CPU time (``time.process_time``), and the ratios of each crowd session's median to the single one's.
Every session is the crowd study's :class:`pipelines.crowd_common.CrowdSession`: the crowd ones draw each
cycle's circle and square crossings, the single one (one pedestrian) runs as :class:`safenav.training.Session`. The
time of a session splits into its stages' (collect: the episodes' draw, the rollouts and decisions; fit:
training) as the session runs them. ``peak_rss_mb`` is the process's peak resident memory during
the session (its high-water mark reset before it starts, so the interpreter and torch count too). Writes results/benchmarks/crowd_session.json.

    python benchmarks/crowd_session.py [--repeats 3] [--size 10x256x100]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402, I001  (one-thread environment before torch loads)
import torch  # noqa: E402

from pipelines.crowd_common import CrowdSession, env_config, estimator_config, train_config  # noqa: E402
from pipelines.running.jobs import peak_rss_mb, reset_peak_rss  # noqa: E402

SESSIONS = {"single": ("pairwise", 1), "flat": ("flat", 5), "deepset": ("deepset", 5)}
TARGET_RATIO = 2.0


def run(name: str, size: tuple[int, int, int]) -> dict[str, float]:
    design, humans = SESSIONS[name]
    session = CrowdSession(100, env_config(humans), estimator_config(design, 5), train_config("aware", *size))
    parts = {"collect": 0.0, "resample": 0.0, "fit": 0.0}
    measured = reset_peak_rss()  # where it cannot be reset (no /proc/self/clear_refs), the peak is not recorded
    wall, cpu = time.perf_counter(), time.process_time()
    while not session.finished:
        for stage in ("collect", "resample", "fit"):
            start = time.perf_counter()
            getattr(session, stage)()
            parts[stage] += time.perf_counter() - start
    return {
        "wall": time.perf_counter() - wall,
        "cpu": time.process_time() - cpu,
        **parts,
        "peak_rss_mb": peak_rss_mb() if measured else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--size", default="10x256x100")
    args = parser.parse_args()
    size = tuple(int(x) for x in args.size.split("x"))
    torch.set_num_threads(1)
    run("deepset", (1, 8, 2))  # warm-up: compiled kernels
    times: dict[str, list[dict[str, float]]] = {name: [] for name in SESSIONS}
    for repeat in range(args.repeats):
        for name in SESSIONS:
            times[name].append(run(name, size))
            print(f"repeat {repeat}: {name} {times[name][-1]['wall']:.1f} s", flush=True)

    def median(values):
        return None if None in values else _common.median(values)

    med = {name: {k: median([t[k] for t in ts]) for k in ts[0]} for name, ts in times.items()}
    figures = {
        "size": list(size),
        "repeats": args.repeats,
        "threads": 1,
        "seed": 100,
        "median_s": med,
        "ratio_to_single_wall": {n: med[n]["wall"] / med["single"]["wall"] for n in ("flat", "deepset")},
        "ratio_to_single_cpu": {n: med[n]["cpu"] / med["single"]["cpu"] for n in ("flat", "deepset")},
        "target_ratio": TARGET_RATIO,
        "meets_target": {n: med[n]["cpu"] / med["single"]["cpu"] <= TARGET_RATIO for n in ("flat", "deepset")},
        "machine": _common.machine(),
        "commit": _common.commit(),
        "versions": _common.versions("torch", "numpy", "numba"),
    }
    _common.publish("crowd_session", figures)


if __name__ == "__main__":
    main()
