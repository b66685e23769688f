"""The reference compute time of each kind and size of job in `make reproduce`'s plan, on one core.

A plan's time estimate (:mod:`pipelines.running.progress`) takes the median compute time of
past jobs of the same kind and size (:func:`pipelines.running.progress.signature`) from the
cache. On an empty cache (a fresh clone) it has none; then it takes them from the file this
script writes, ``results/benchmarks/job_times.json``, so that the first plan printed gives a
total.

The script plans every study at ``--budget`` (paper by default) as reproduce plans them, into a
fresh temporary cache, and runs one job of each signature there, one after another on one core
with one BLAS/OpenMP thread (``execute``, as a worker runs it): the sessions first, then for each
other signature a job whose sessions already ran if there is one, else the first job with its
upstream jobs (a job that fails is named in ``failed``, its signature in ``unmeasured``). Each job's ``compute_s`` (what its cache entry records) is the signature's
reference time; a signature measured more than once (an upstream job run again for another
signature) keeps the median. It writes the machine, the commit, the per-signature times and how
many jobs of the plan each covers, and the plan's total on 1 and 2 workers from them, into
``results/benchmarks/job_times.json`` at the paper budget (the file plans read), else
``job_times_<budget>.json``.

    python benchmarks/job_times.py [--budget paper]
"""

from __future__ import annotations

import os
import sys
import time

# One CPU before anything starts a thread pool: what `taskset -c N` does, N the first CPU this process may use.
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import argparse  # noqa: E402
import contextlib  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402, I001  (one-thread environment before torch loads)
from plan import plan_reproduce  # noqa: E402
from pipelines.planning.studies import BUDGETS  # noqa: E402
from pipelines.running.jobs import execute  # noqa: E402
from pipelines.running.progress import REFERENCE_NAME, signature  # noqa: E402


class _Skipped(Exception):
    """A job (or one it reads) failed: its signature gets no reference time."""


def chains(plans) -> tuple[dict, dict]:
    """(every planned job by key, the jobs of each signature in plan order), over the plans of every study."""
    by_key, by_signature = {}, defaultdict(list)
    for plan in plans.values():
        for spec in plan.jobs:
            key = plan.key_of(spec)
            if key not in by_key:
                by_key[key] = spec
                by_signature[signature(spec.kind, spec.key_inputs)].append(key)
    return by_key, by_signature


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="paper", choices=BUDGETS)
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="safenav-job-times-"))
    load_before = os.getloadavg()
    started = time.perf_counter()
    times: dict[tuple, list[float]] = defaultdict(list)
    done: set[str] = set()
    failed: dict[str, str] = {}
    try:
        planned, _ = plan_reproduce(args.budget, folder / "run", shared=True)
        by_key, by_signature = chains({name: one.plan for name, one in planned.items()})

        def run(key: str) -> None:
            spec = by_key[key]
            for upstream in spec.upstream:
                if upstream not in done:
                    run(upstream)
            try:
                result = execute(spec)
            except Exception as err:  # noqa: BLE001  (recorded, and the other signatures still measured)
                failed[key] = f"{spec.kind} {spec.label}: {type(err).__name__}: {err}"
                print(f"failed: {failed[key]}", flush=True)
                raise _Skipped from err
            done.add(key)
            if not result["cached"]:
                times[signature(spec.kind, spec.key_inputs)].append(float(result["compute_s"]))
                print(f"{spec.kind} {spec.label}: {result['compute_s']:.1f} s", flush=True)

        order = sorted(by_signature, key=lambda sig: (sig[0] != "session", str(sig)))
        for sig in order:
            if times.get(sig):
                continue
            keys = by_signature[sig]
            ready = [key for key in keys if all(u in done for u in by_key[key].upstream)]
            with contextlib.suppress(_Skipped):
                run((ready or keys)[0])
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    signatures = [
        {
            "signature": list(sig),
            "compute_s": _common.median(times[sig]),
            "runs_s": times[sig],
            "jobs_in_plan": len(by_signature[sig]),
        }
        for sig in sorted(by_signature, key=str)
        if times.get(sig)
    ]
    missing = [list(sig) for sig in sorted(by_signature, key=str) if not times.get(sig)]
    one_worker = sum(row["compute_s"] * row["jobs_in_plan"] for row in signatures)
    figures = {
        "budget": args.budget,
        "signatures": signatures,
        "distinct_jobs": len(by_key),
        "unmeasured": missing,
        "failed": sorted(failed.values()),
        "total_one_worker_s": one_worker,
        "total_two_workers_s": one_worker / 2,
        "note": "one job per signature, one core, one BLAS thread; a plan's estimate divides by its workers",
        "wall_s": time.perf_counter() - started,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "machine": _common.machine(),
        "versions": _common.versions("torch", "numpy"),
        "git": _common.commit(),
    }
    # the paper plan's file is the one plans read (progress.REFERENCE); another budget's lies beside it
    path = _common.write(REFERENCE_NAME if args.budget == "paper" else f"{REFERENCE_NAME}_{args.budget}", figures)
    print(
        f"wrote {path}: {len(signatures)} signatures, the plan's {len(by_key)} jobs {one_worker / 3600:.2f} h on one worker"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
