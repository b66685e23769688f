"""The robot baselines on CrowdNav's test cases: CrowdNav's table per scenario, logged to MLflow.

    python -m pipelines.crowd_baselines [--cases 500] [--out FOLDER]
        [--scenarios circle_crossing,circle_crossing_visible,...] [--policies goal_seeker,orca,ga3c,...]

Each policy of ``safenav.agent.robot_policies`` drives the robot over the same fixed test cases
(case i seeded 1000 + i) of each scenario of ``safenav.env.crowdnav.SCENARIOS`` (5 humans; the
circle and the square crossing, each with an invisible and a visible robot). The metrics are
``safenav.env.crowd_metrics``'. Writes ``baselines.csv`` (one row per scenario and policy),
``baselines.md`` (one table per scenario, with the commit and the job-code hash) and
``provenance.json`` into ``--out``, and one MLflow run per row (experiment ``crowd_baselines``,
metrics ``crowd/<name>``) into the project's store (``mlruns/mlflow.db``, or
``$MLFLOW_TRACKING_URI``). The default ``--out`` is ``results/crowd`` for the run of every case, scenario and
default policy, and ``results/smoke/crowd`` for any other: ``--cases 1`` runs one case of each in seconds there.
``results/crowd`` refuses any other run.

Every argument is checked before any case runs: a bad one is refused with the valid choices.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from pipelines.planning.config import ROOT, ConfigError, check_output_location, check_repeated_options, path_argument
from safenav.agent.robot_policies import ROBOT_POLICIES, make_robot_policy
from safenav.env.crowd_metrics import summarize
from safenav.env.crowdnav import SCENARIOS, get_scenario, run_cases

EXPERIMENT = "crowd_baselines"
DEFAULT_SCENARIOS = ("circle_crossing", "circle_crossing_visible", "square_crossing", "square_crossing_visible")
#: The field's baselines; ``primitive_seeker`` (the goal-seeker in the paper's action set) is left out by default: from
#: a start facing the goal it drives the goal-seeker's own straight line.
DEFAULT_POLICIES = ("goal_seeker", "orca", "ga3c")
#: The files whose code decides the results: their hash is the job code of the results' provenance.
CODE_FILES = (
    "pipelines/crowd_baselines.py",
    "safenav/env/crowdnav.py",
    "safenav/env/crowd_metrics.py",
    "safenav/env/orca.py",
    "safenav/env/ga3c.py",
    "safenav/env/primitives.py",
    "safenav/agent/robot_policies.py",
)
#: The table's columns: (metric, header, format).
COLUMNS = (
    ("success_rate", "success", "{:.2f}"),
    ("collision_rate", "collision", "{:.2f}"),
    ("timeout_rate", "timeout", "{:.2f}"),
    ("navigation_time", "nav. time (s)", "{:.2f}"),
    ("discomfort_per_step", "discomfort_per_step", "{:.3f}"),
    ("min_separation_discomfort", "min sep. in disc. (m)", "{:.3f}"),
    ("path_length", "path length (m)", "{:.2f}"),
    ("extra_time_p50", "extra time p50 (s)", "{:.2f}"),
    ("extra_time_p75", "p75 (s)", "{:.2f}"),
    ("extra_time_p90", "p90 (s)", "{:.2f}"),
)


def code_hash() -> str:
    """The hash of :data:`CODE_FILES` (names and bytes), 16 hex digits, as a sweep kind's code version."""
    # deferred: the provenance module loads every job kind, which the argument checks do not need
    from pipelines.reporting.provenance import files_version

    return files_version(CODE_FILES)


def _choices(text: str, valid, what: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"no {what} given in {text!r}; valid choices: {', '.join(sorted(valid))}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown {what} {unknown}; valid choices: {', '.join(sorted(valid))}")
    if len(set(names)) < len(names):
        raise argparse.ArgumentTypeError(f"a {what} is named twice in {text!r}")
    return names


def _cases(text: str) -> int:
    limit = min(sc.num_cases for sc in SCENARIOS.values())
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an integer: give a number of cases from 1 to {limit}"
        ) from None
    if not 1 <= value <= limit:
        raise argparse.ArgumentTypeError(f"{value} cases: give a number from 1 to {limit} (CrowdNav's test cases)")
    return value


#: The committed folder, which only a run of every case, scenario and default policy writes; other runs default to
#: the smoke folder (not committed).
COMMITTED_OUT, SMOKE_OUT = ROOT / "results" / "crowd", ROOT / "results" / "smoke" / "crowd"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pipelines.crowd_baselines", description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=_cases, default=500, help="test cases 0 .. N-1 of each scenario (default 500)")
    p.add_argument(
        "--out",
        type=path_argument,
        default=None,
        help="results folder (default results/crowd for every case, scenario and default policy, else "
        "results/smoke/crowd)",
    )
    p.add_argument(
        "--scenarios",
        type=lambda t: _choices(t, SCENARIOS, "scenario"),
        default=list(DEFAULT_SCENARIOS),
        help=f"comma-separated, of {', '.join(SCENARIOS)}",
    )
    p.add_argument(
        "--policies",
        type=lambda t: _choices(t, ROBOT_POLICIES, "robot policy"),
        default=list(DEFAULT_POLICIES),
        help=f"comma-separated, of {', '.join(ROBOT_POLICIES)} (default {','.join(DEFAULT_POLICIES)})",
    )
    p.add_argument("--no-mlflow", action="store_true", help="write the files only, log nothing")
    return p


def tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI``, else the project's local store (``mlruns/mlflow.db``, as ``conf/tracking/local``)."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{ROOT / 'mlruns' / 'mlflow.db'}"


def run(cases: int, scenarios: list[str], policies: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per (scenario, policy): the scenario, the policy and :func:`~safenav.env.crowd_metrics.summarize`."""
    rows = []
    for name in scenarios:
        sc = get_scenario(name)
        for policy_name, policy in policies.items():
            start = time.perf_counter()
            result = run_cases(sc, policy, cases)
            metrics = summarize(result.records, sc.time_limit, sc.dt)
            rows.append(
                {
                    "scenario": sc.name,
                    "layout": sc.layout,
                    "robot_visible": sc.robot_visible,
                    "humans": sc.num_humans,
                    "policy": policy_name,
                    **metrics,
                    "wall_time_s": round(time.perf_counter() - start, 2),
                    "_records": result.records,
                }
            )
            print(
                f"{sc.name:24s} {policy_name:16s} success {metrics['success_rate']:.2f} "
                f"collision {metrics['collision_rate']:.2f} timeout {metrics['timeout_rate']:.2f} "
                f"time {metrics['navigation_time']:.2f} s",
                flush=True,
            )
    return rows


def _fmt(value: float, pattern: str) -> str:
    return "–" if isinstance(value, float) and math.isnan(value) else pattern.format(value)


def common_extra_times(rows: list[dict[str, Any]], scenario: str) -> tuple[int, dict[str, tuple[float, ...]]]:
    """The lab's convention: extra-time percentiles over the cases every policy of ``scenario`` solves."""
    import numpy as np

    mine = [r for r in rows if r["scenario"] == scenario]
    solved = set.intersection(*({e.case for e in r["_records"] if e.outcome == "success"} for r in mine))
    out = {}
    for r in mine:
        extra = [e.extra_time for e in r["_records"] if e.case in solved]
        out[r["policy"]] = tuple(float(np.percentile(extra, q)) for q in (50, 75, 90)) if extra else (math.nan,) * 3
    return len(solved), out


def markdown(rows: list[dict[str, Any]], cases: int, provenance_text: str, command: str) -> str:
    lines = [
        "# Robot baselines on CrowdNav's test cases",
        "",
        f"{provenance_text}; {cases} test cases per scenario (case i seeded 1000 + i, CrowdNav's test set), "
        "5 humans (ORCA as CrowdNav sets it), robot radius 0.3 m, v_pref 1 m/s, (0, -4) -> (0, 4), dt 0.25 s, "
        "time limit 25 s (timeout at 24 s).",
        "",
        f"Made by `{command}`. Definitions: `safenav/env/crowd_metrics.py` (CrowdNav's outcome precedence and "
        "metrics). Navigation time, path length and extra time are over each policy's successful episodes; "
        "`discomfort_per_step` is danger steps (boundary gap < 0.2 m) over total steps; the separation is the "
        "mean smallest gap over those steps; extra time is the time minus the straight-line time (8 s).",
    ]
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        sc = get_scenario(scenario)
        mine = [r for r in rows if r["scenario"] == scenario]
        robot = "visible (the humans avoid it)" if sc.robot_visible else "invisible (the humans ignore it)"
        lines += ["", f"## {scenario}: {sc.layout.replace('_', ' ')}, robot {robot}", ""]
        lines.append("| policy | " + " | ".join(h for _, h, _ in COLUMNS) + " |")
        lines.append("|---|" + "---:|" * len(COLUMNS))
        for r in mine:
            lines.append(f"| {r['policy']} | " + " | ".join(_fmt(r[k], f) for k, _, f in COLUMNS) + " |")
        solved, common = common_extra_times(rows, scenario)
        shown = ", ".join(f"{p} {' / '.join(_fmt(v, '{:.2f}') for v in q)}" for p, q in common.items())
        lines += ["", f"Extra time p50 / p75 / p90 (s) over the {solved} cases every policy above solves: {shown}."]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list[dict[str, Any]], columns: dict[str, str]) -> None:
    fields = [k for k in rows[0] if not k.startswith("_")] + list(columns)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({**{k: v for k, v in r.items() if not k.startswith("_")}, **columns})


def log_mlflow(uri: str, rows: list[dict[str, Any]], cases: int, tags: dict[str, str]) -> dict[str, str]:
    """One FINISHED run per row (params: the scenario's fields, the policy, the cases; metrics ``crowd/<name>``)."""
    from mlflow.entities import Metric, Param

    from pipelines.running.tracking import RUN_NAME, mlflow_client

    client = mlflow_client(uri)
    found = client.get_experiment_by_name(EXPERIMENT)
    experiment = found.experiment_id if found else client.create_experiment(EXPERIMENT)
    runs = {}
    for r in rows:
        sc = get_scenario(r["scenario"])
        name = f"{r['scenario']}/{r['policy']}"
        run = client.create_run(experiment, tags={RUN_NAME: name, **tags})
        params = {f"scenario.{k}": str(v) for k, v in vars(sc).items()} | {"policy": r["policy"], "cases": str(cases)}
        metrics = [
            Metric(f"crowd/{k}", float(v), 0, 0)
            for k, v in r.items()
            if isinstance(v, float) and not k.startswith("_") and k != "wall_time_s"
        ]
        client.log_batch(run.info.run_id, metrics=metrics, params=[Param(k, v) for k, v in params.items()])
        client.set_terminated(run.info.run_id, "FINISHED")
        runs[name] = run.info.run_id
    return runs


def main(argv: list[str] | None = None) -> Path:
    args_list = list(sys.argv[1:] if argv is None else argv)
    p = parser()
    check_repeated_options(args_list, p)
    args = p.parse_args(args_list)
    custom = [name for name in ("cases", "scenarios", "policies") if getattr(args, name) != p.get_default(name)]
    if args.out is None:
        args.out = SMOKE_OUT if custom else COMMITTED_OUT
    try:
        check_output_location(args.out, "results folder")
    except ConfigError as err:
        p.error(str(err))
    if args.out.exists() and not args.out.is_dir():
        p.error(f"--out {str(args.out)!r} is a file; give a folder, e.g. results/crowd")
    if custom and args.out.resolve() == COMMITTED_OUT.resolve():
        p.error(
            f"results/crowd holds the baselines on every case, scenario and default policy; a run with other "
            f"{', '.join(f'--{name}' for name in custom)} goes to another folder: give --out (e.g. results/smoke/crowd)"
        )
    try:  # builds every policy now: missing GA3C weights are refused before any case runs
        policies = {name: make_robot_policy(name) for name in args.policies}
    except ValueError as err:
        p.error(str(err))
    uri = None if args.no_mlflow else tracking_uri()
    from pipelines.reporting import provenance as prov
    from pipelines.running.progress import shell_command

    checkout = prov.Provenance.of_checkout()
    job = code_hash()
    provenance = prov.Provenance(checkout.commit, checkout.dirty, {EXPERIMENT: job})
    command = shell_command("pipelines.crowd_baselines", args_list)
    start = time.perf_counter()
    rows = run(args.cases, args.scenarios, policies)
    wall = time.perf_counter() - start
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "baselines.csv", rows, provenance.columns())
    (out / "baselines.md").write_text(markdown(rows, args.cases, provenance.text(), prov.shown(command)))
    tags = {"commit": provenance.short_commit, "code_hash": provenance.code_hash, "crowd.code_version": job}
    runs = log_mlflow(uri, rows, args.cases, tags) if uri else {}
    header = prov.run_header(provenance, command, "crowd", args_list, wall, uri or "none")
    entry = {
        "role": "crowd robot baselines",
        "experiment": EXPERIMENT if uri else None,
        "parent_run": None,
        "runs": runs,
        "seeds": [1000 + i for i in range(args.cases)],
        "command": prov.shown(command),
        "commit": provenance.commit,
        "sizes": {"cases": args.cases, "scenarios": args.scenarios, "policies": args.policies},
        "kinds": {EXPERIMENT: job},
        "code_files": list(CODE_FILES),
        "jobs": len(rows),
        "computed": len(rows),
        "wall_time_s": round(wall, 1),
    }
    prov.write_entry(out.resolve(), header, EXPERIMENT, entry)
    print(f"wrote {out / 'baselines.csv'}, {out / 'baselines.md'} and {out / prov.FILE} ({provenance.text('')})")
    return out


if __name__ == "__main__":
    main()
