"""How a sweep scales with workers: the joblib launcher and the Dask launcher at 1 and 2 workers.

The same study (``python -m pipelines.sweep`` with ``--overrides``; by default both models, the
paper's five scenarios, 2 seeds at the quick budget: 4 sessions and 20 evaluations) runs
from an empty cache and an empty MLflow store four times:

- ``joblib``: ``launcher=local n_jobs=W`` (loky processes), W = 1 and 2;
- ``dask``: ``launcher=dask`` against a ``dask.distributed.LocalCluster`` of W single-threaded worker
  processes, listening on 127.0.0.1 and closed afterwards, W = 1 and 2.

Each run's wall time is the sweep command's, planning and MLflow logging included. ``compute_s``
sums the jobs' own compute times (their cache entries' ``compute_s``); ``speedup`` is the
1-worker wall time over the 2-worker one, of the same launcher.

The per-job scheduling overhead of Dask is measured apart: ``--tasks`` no-op tasks go through
joblib's Dask backend on the 1-worker cluster, one task per batch (``batch_size=1``, as a sweep's
long jobs are sent), and ``dask_overhead_per_task_s`` is their wall time per task;
``dask_minus_joblib_per_job_s`` is the sweep's 1-worker Dask wall time minus its 1-worker joblib
one, per job. From it and the job list of the paper-budget ``make reproduce`` (its cache, if
``--reproduce-cache`` names it: every job's ``compute_s`` and its kind), ``projection`` estimates that run's time on
16 and 64 workers: the longest of (total compute + overhead x jobs) / workers and the critical path
(the longest session plus the longest job that waits for it), a bound that assumes every worker is
as fast as one core here and the cache and tracking store keep up.

It writes ``results/benchmarks/scaling.json``.

    python benchmarks/scaling.py [--reproduce-cache cache] [--tasks 200]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402, I001  (one-thread environment before torch loads)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OVERRIDES = [
    "budget=quick",
    "model=aware,unaware",
    "+scenario=clean,noise,dropped,mask_vel,mask_pos",
    "seed=range(2)",
]


def _sweep(overrides: list[str], extra: list[str], root: Path) -> dict:
    """Run the sweep from an empty cache and store under ``root``; its wall time and the jobs' compute."""
    cache, store = root / "cache", root / "mlflow.db"
    command = [
        sys.executable,
        "-m",
        "pipelines.sweep",
        *overrides,
        *extra,
        f"paths.cache={cache}",
        f"tracking.uri=sqlite:///{store}",
        "progress=false",
    ]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the sweep failed ({done.returncode}): {done.stderr[-2000:]}")
    computes = [json.loads(p.read_text())["compute_s"] for p in cache.glob("*/*/result.json")]
    return {"wall_s": wall, "jobs": len(computes), "compute_s": sum(computes)}


def _cluster(workers: int):
    from dask.distributed import LocalCluster  # deferred: only this benchmark needs a cluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        env={"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    )


def _noop(i: int) -> int:
    return i


def dask_overhead(tasks: int) -> float:
    """Seconds per no-op task through joblib's Dask backend on a 1-worker local cluster (median of 3)."""
    from dask.distributed import Client  # deferred: only this benchmark needs a cluster
    from joblib import Parallel, delayed, parallel_config

    times = []
    with _cluster(1) as cluster, Client(cluster) as client, client.as_current(), parallel_config(backend="dask"):
        Parallel(n_jobs=-1)(delayed(_noop)(i) for i in range(10))  # warm the worker
        for _ in range(3):
            start = time.perf_counter()
            Parallel(n_jobs=-1, batch_size=1)(delayed(_noop)(i) for i in range(tasks))
            times.append((time.perf_counter() - start) / tasks)
    return statistics.median(times)


def projection(cache: Path, overhead_s: float, workers=(16, 64)) -> dict:
    """The paper-budget run's time on ``workers`` workers, from its cache's job list (module docstring)."""
    paths = sorted(cache.glob("*/*/result.json"))
    jobs = [json.loads(p.read_text()) for p in paths]
    if not jobs:
        raise ValueError(f"no cache entries under {cache}: give the cache of a finished make reproduce")
    total = sum(j["compute_s"] for j in jobs)
    by_kind: dict[str, list[float]] = {}
    for path, j in zip(paths, jobs, strict=True):
        by_kind.setdefault(path.parent.parent.name, []).append(j["compute_s"])  # cache/<kind>/<key>/
    sessions = by_kind.get("session", [0.0])
    others = [t for kind, ts in by_kind.items() if kind != "session" for t in ts] or [0.0]
    critical = max(sessions) + max(others)
    out = {
        "jobs": len(jobs),
        "total_compute_s": total,
        "critical_path_s": critical,
        "kinds": {
            k: {"jobs": len(v), "compute_s": sum(v), "median_s": statistics.median(v)} for k, v in by_kind.items()
        },
    }
    for w in workers:
        out[f"workers_{w}_s"] = max((total + overhead_s * len(jobs)) / w, critical)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--overrides", nargs="*", default=DEFAULT_OVERRIDES, help="the sweep's overrides")
    parser.add_argument("--tasks", type=int, default=200, help="no-op tasks for the Dask overhead")
    parser.add_argument("--reproduce-cache", type=Path, default=None, help="the cache of a paper-budget reproduce")
    args = parser.parse_args(argv)
    if args.tasks < 1:
        parser.error(f"--tasks must be >= 1, got {args.tasks}")
    if args.reproduce_cache is not None and not args.reproduce_cache.is_dir():
        parser.error(f"--reproduce-cache {args.reproduce_cache} is not a folder")

    runs: dict[str, dict[str, dict]] = {"joblib": {}, "dask": {}}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(dir="/tmp") as tmp:
            runs["joblib"][str(workers)] = _sweep(args.overrides, ["launcher=local", f"n_jobs={workers}"], Path(tmp))
        with tempfile.TemporaryDirectory(dir="/tmp") as tmp, _cluster(workers) as cluster:
            address = cluster.scheduler_address
            runs["dask"][str(workers)] = _sweep(
                args.overrides, ["launcher=dask", f"launcher.address={address}"], Path(tmp)
            )
    for launcher in runs.values():
        launcher["speedup"] = launcher["1"]["wall_s"] / launcher["2"]["wall_s"]
    overhead = dask_overhead(args.tasks)
    one = runs["dask"]["1"]
    # The sweep's own measure of it: what one Dask worker takes beyond one loky worker, per job.
    per_job = (one["wall_s"] - runs["joblib"]["1"]["wall_s"]) / max(one["jobs"], 1)
    result = {
        "overrides": args.overrides,
        "runs": runs,
        "dask_overhead_per_task_s": overhead,
        "dask_minus_joblib_per_job_s": per_job,
        "machine": _common.machine(),
        **_common.commit(),
    }
    if args.reproduce_cache is not None:
        result["projection"] = projection(args.reproduce_cache, overhead)
    _common.write("scaling", result)
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
