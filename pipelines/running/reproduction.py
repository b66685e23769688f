"""One reproduce run (:mod:`pipelines.reproduce`): check, plan every study, run them, write and log the results.

Every study's sweep is planned and checked before any runs; the studies then run
through :mod:`pipelines.sweep` (cached and tracked); each study's outputs are written
from its FINISHED MLflow runs (:mod:`pipelines.reporting.outputs`), with the run's
:class:`~pipelines.reporting.provenance.Provenance` in every table and figure title; each
folder gets its ``provenance.json``, the results folder its run record (``README.md``), and
each study's parent run its files.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines import demo_episode, sweep
from pipelines.planning.checks import check_sweep
from pipelines.planning.config import (
    ConfigError,
    allows_external,
    check_output_location,
    compose_config,
    path_argument,
)
from pipelines.planning.studies import (
    BUDGETS,
    COMMITTED,
    STUDY_NAMES,
    Study,
    cli_seed_count,
    default_out,
    folders,
    load_all,
)
from pipelines.reporting import provenance, report
from pipelines.reporting.outputs import StudyRun, Written, write_all
from pipelines.reporting.record import record, write_record
from pipelines.running.progress import plan_lines, shell_command, total_lines
from pipelines.running.tracking import Tracker

#: What the run is doing, for the one line Ctrl-C prints (see :func:`main`).
_stage = {"now": "starting", "resume": "python -m pipelines.reproduce"}


@dataclass
class Planned:
    """One study of the run: its plan, then (once it has run) its outcome and wall time."""

    study: Study
    seeds: int
    overrides: list[str]
    plan: sweep.Plan
    outcome: dict[str, Any] | None = None
    wall_s: float = 0.0

    @property
    def command(self) -> str:
        return shell_command("pipelines.sweep", self.overrides)

    @property
    def computed(self) -> int:
        return sum(not r.get("cached", False) for r in (self.outcome or {}).get("results", []))


def parser(description: str) -> argparse.ArgumentParser:
    """The arguments of ``python -m pipelines.reproduce``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--budget", default="paper", help="smoke, quick or paper")
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="seeds of the studies with cli_seeds: true, table1 (default: each file's count for the budget)",
    )
    parser.add_argument("--n-jobs", type=int, default=-1)
    parser.add_argument(
        "--out",
        type=path_argument,  # "" would be the working directory
        default=None,
        help="where the results go (default: results/ at the paper budget and the studies' seed "
        "counts, results/<budget>/ for another budget, results/paper-<N>-seeds/ with --seeds)",
    )
    parser.add_argument(
        "--demo",
        type=path_argument,
        default=None,
        help="also draw the environment's demo figure (pipelines.demo_episode) here, after the checks",
    )
    parser.add_argument(
        "--status",
        action="store_true",
        help="compute nothing: list each results folder (of --budget, --seeds or --out) as current or stale",
    )
    parser.add_argument(
        "--studies",
        default=None,
        help="only these studies (comma-separated names of conf/studies/) and the studies their outputs read; "
        "their results go to results/<budget>-studies/ (results/paper-<N>-seeds-studies/ with --seeds), never "
        "into a run of every study's folder; each such run rewrites that folder's run record. With --status: "
        "only those studies' folders of the folder --status reads (results/, or --out)",
    )
    parser.add_argument("overrides", nargs="*", help="extra config overrides for every study (key=value)")
    return parser


def chosen_studies(studies: dict[str, Study], names: str | None) -> dict[str, Study]:
    """``studies``, or with ``--studies`` those named and every study their outputs read (in ``studies``' order):
    the side studies of a Table 1's claims, the study a ``compare`` sets beside, every diagnosis study of the
    diagnosis figure; and for a side study (it writes nothing itself), the study whose claims write its files.
    ConfigError for a name that is no study."""
    if names is None:
        return studies
    wanted = [name.strip() for name in names.split(",")]
    unknown = [name for name in wanted if name not in studies]
    if unknown:
        raise ConfigError(f"--studies {names!r}: {unknown} is not a study; valid: {', '.join(studies)}")
    keep: set[str] = set()
    pending = list(wanted)
    while pending:
        name = pending.pop()
        if name in keep:
            continue
        keep.add(name)
        study = studies[name]
        pending += [*study.claims_with, *([study.compare["with"]] if study.compare else [])]
        pending += [other for other, s in studies.items() if name in s.claims_with]
        if "diagnosis" in study.outputs:
            pending += [other for other, s in studies.items() if "diagnosis" in s.outputs]
    return {name: study for name, study in studies.items() if name in keep}


def status(args: argparse.Namespace) -> int:
    """Print each results folder's freshness against the checkout's job code; 0 (staleness is no error)."""
    if args.budget not in BUDGETS:
        print(f"error: unknown budget {args.budget!r}; valid: {sorted(BUDGETS)}", file=sys.stderr)
        return 2
    try:
        every = load_all(STUDY_NAMES)
        studies = chosen_studies(every, args.studies)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else default_out(args.budget, args.seeds, cli_seed_count(every))
    only = None if args.studies is None else set(folders(studies))
    print("\n".join(provenance.status_lines(out, folders(every), only)), flush=True)
    return 0


def main(args: argparse.Namespace, raw: list[str]) -> int:
    """:func:`reproduce`, ended by Ctrl-C with one line: where it was, that finished jobs are cached, how to resume."""
    try:
        return reproduce(args, raw)
    except KeyboardInterrupt:
        print(
            f"interrupted while {_stage['now']}; every finished job is cached: resume with {_stage['resume']}",
            file=sys.stderr,
            flush=True,
        )
        return sweep.EXIT_INTERRUPTED


def argument_error(args: argparse.Namespace) -> str | None:
    """What is wrong with the parsed arguments (None if nothing)."""
    if args.budget not in BUDGETS:
        return f"unknown budget {args.budget!r}; valid: {sorted(BUDGETS)}"
    other = [o for o in args.overrides if o.lstrip("+").startswith("budget=") and o.split("=", 1)[1] != args.budget]
    if other:  # the folder, experiments and stamps follow --budget: another budget would mislabel every result
        return (
            f"reproduce takes the budget as --budget NAME (here {args.budget!r}), not as the override "
            f"{other[0]}; valid: {sorted(BUDGETS)}"
        )
    if args.seeds is not None and args.seeds < 2:
        return f"--seeds must be at least 2 (confidence intervals need two), got {args.seeds}"
    return None


def results_folder(args: argparse.Namespace, studies: dict[str, Study]) -> Path:
    """``--out``, or the default folder of the budget and seeds (of the budget, ``results/<budget>-studies/``, with
    ``--studies``); ConfigError for another budget or some of the studies into results/."""
    whole = default_out(args.budget, args.seeds, cli_seed_count(studies))
    some = COMMITTED / f"{'paper' if whole == COMMITTED else whole.name}-studies"
    if args.out is None:
        return some if args.studies is not None else whole
    if args.studies is not None and _holds_a_whole_run(args.out):
        raise ConfigError(
            f"--out {args.out} is the folder of a run of every study; --studies {args.studies} would rewrite its "
            f"run record with some of them (leave out --out: {provenance.shown_path(some)}/)"
        )
    if args.budget != "paper" and args.out.expanduser().resolve() == COMMITTED.resolve():
        raise ConfigError(
            f"--out {args.out} holds the committed paper-budget results; budget {args.budget!r} "
            f"writes to results/{args.budget}/ by default (leave out --out)"
        )
    return args.out


def _holds_a_whole_run(out: Path) -> bool:
    """Whether ``out`` is a folder that a run of every study writes by default: results/, results/<budget>/ or
    results/paper-<N>-seeds/."""
    where = out.expanduser().resolve()
    committed = COMMITTED.resolve()
    if where == committed:
        return True
    return where.parent == committed and (
        where.name in BUDGETS or re.fullmatch(r"paper-\d+-seeds", where.name) is not None
    )


def plan_studies(args: argparse.Namespace, studies: dict[str, Study]) -> dict[str, Planned]:
    """Every study's sweep, planned and checked (nothing made), then its cache and store prepared; ConfigError."""
    _stage["now"] = f"planning {len(studies)} studies"
    print(
        f"reproduce: planning {len(studies)} studies at budget '{args.budget}' (composing and checking every "
        f"job before any runs) -> {args.out}",
        flush=True,
    )
    planned = {}
    # One composer for every study: each config file read and each group list merged once (each study's own
    # composer cost about a second to build, 15 s of the paper plan; benchmarks/plan.py).
    with sweep.shared_composition():
        for name, study in studies.items():
            seeds = args.seeds if study.cli_seeds and args.seeds is not None else study.seeds[args.budget]
            overrides = study.overrides(args.budget, seeds, args.n_jobs, list(args.overrides))
            first = check_sweep(overrides)  # its size first: nothing is expanded before it is known
            check_output_location(args.out, "--out", allows_external(compose_config(first)))
            planned[name] = Planned(study, seeds, overrides, sweep.plan(overrides, prepare=False))
    for one in planned.values():  # every study checked before anything is made
        sweep.prepare_outputs(one.plan)
    return planned


def run_studies(planned: dict[str, Planned], resume: str) -> int:
    """Each study's sweep in turn; 0, or the exit code of the first that did not finish."""
    for name, one in planned.items():
        _stage["now"] = f"running study {name}"
        t0 = time.perf_counter()
        code, one.outcome = sweep.run_reporting(
            one.plan, one.command.removeprefix("python -m pipelines.sweep "), resume=resume, label=name
        )
        if one.outcome is None:
            if code != sweep.EXIT_INTERRUPTED:  # an interruption has said so in its own line
                print(f"error: study {name} did not finish; run `{resume}` again to resume", file=sys.stderr)
            return code
        one.wall_s = time.perf_counter() - t0
        print(
            f"reproduce: study {name} done: {len(one.plan.jobs)} jobs ({one.computed} computed) in "
            f"{one.wall_s / 60:.1f} min",
            flush=True,
        )
    return 0


def write_provenance(
    args: argparse.Namespace, planned: dict[str, Planned], made: provenance.Provenance, wall_s: float, command: str
) -> tuple[dict[str, Any], dict[str, dict], list[Path]]:
    """``provenance.json`` into each folder the studies' outputs write (``args``: the run's budget, overrides and
    results folder); (the run's header, each study's entry, the files written)."""
    entries = {
        name: provenance.study_entry(p.study, p.plan, p.overrides, p.outcome["parent_run_id"], p.wall_s, p.computed)
        for name, p in planned.items()
    }
    uri = next(iter(planned.values())).plan.settings["tracking_uri"]
    header = provenance.run_header(made, command, args.budget, list(args.overrides), wall_s, uri)
    places = folders({name: p.study for name, p in planned.items()})
    return header, entries, provenance.write(args.out, header, entries, places)


def write_results(
    args: argparse.Namespace, planned: dict[str, Planned], made: provenance.Provenance, started: float, command: str
) -> Written:
    """Every study's outputs, each folder's provenance.json and the run record (the wall time: since ``started``,
    a :func:`time.perf_counter`); the files of each study."""
    _stage["now"] = "writing the results (every job of every study has finished)"
    args.out.mkdir(parents=True, exist_ok=True)
    runs = {name: StudyRun(name, p.study, p.plan, args.out, args.budget, made) for name, p in planned.items()}
    written = write_all(runs)
    header, entries, proofs = write_provenance(args, planned, made, time.perf_counter() - started, command)
    files = sorted({str(path.relative_to(args.out)) for paths in written.values() for path in paths})
    files += [str(path.relative_to(args.out)) for path in proofs]
    episodes = [r.episode | {"study": name} for name, r in runs.items() if r.episode is not None]
    write_record(args.out / "README.md", record(header, entries, files, episodes))
    return written


def publish_results(args: argparse.Namespace, planned: dict[str, Planned], written: Written) -> list[Path]:
    """Each folder's page (``report.html``) and the index, then each study on MLflow (:func:`report.publish`: its
    parent run named and carrying its folder's files, its experiment described, the reader's views), with the
    claims, the run record and any file of the study written outside its folder. Returns the pages written."""
    _stage["now"] = "writing the report pages and logging the results to MLflow"
    pages = report.write_all(args.out)
    for name, one in planned.items():
        settings = one.plan.settings
        tracker = Tracker(settings["tracking_uri"], settings["experiment"], settings["artifact_root"])
        run_id = one.outcome["parent_run_id"]
        seeds = {n: p.seeds for n, p in planned.items()}
        report.publish(tracker.client, tracker.experiment_id, run_id, name, args.out, args.budget, seeds)
        folder = (args.out / one.study.folder).resolve()
        extra = [*written.get(name, []), args.out / "claims.md", args.out / "README.md"]
        for path in dict.fromkeys(p for p in extra if p.is_file() and p.resolve().parent != folder):
            where = path.parent.resolve().relative_to(args.out.resolve())
            tracker.client.log_artifact(run_id, str(path), "results" if str(where) == "." else f"results/{where}")
    return pages


def reproduce(args: argparse.Namespace, raw: list[str]) -> int:
    """The run of ``args`` (``raw``: the arguments as given, for the command that resumes it); its exit code."""
    resume = shell_command("pipelines.reproduce", raw)
    _stage.update(now="checking the arguments", resume=resume)
    error = argument_error(args)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    made = provenance.Provenance.of_checkout()  # before the run rewrites results/
    try:
        if args.demo is not None:
            demo_episode.check_out(args.demo)  # a folder, or a file that is no .png, before any planning
        studies = chosen_studies(load_all(STUDY_NAMES), args.studies)
        args.out = results_folder(args, studies)
        planned = plan_studies(args, studies)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, one in planned.items():
        for line in plan_lines(name, one.plan):
            print(f"reproduce: {line}", flush=True)
    for line in total_lines({name: one.plan for name, one in planned.items()}):
        print(f"reproduce: {line}", flush=True)
    if args.demo is not None:
        _stage["now"] = "drawing the demo figure"
        demo_episode.main(["--out", str(args.demo)])
    code = run_studies(planned, resume)
    if code != 0:
        return code
    written = write_results(args, planned, made, started, resume)
    publish_results(args, planned, written)
    if (args.out / "claims.md").is_file():
        print((args.out / "claims.md").read_text())
    for name, one in planned.items():
        print(f"reproduce: {name}: {one.wall_s / 60:.1f} min", flush=True)
    print(json.dumps({"wall_time_s": time.perf_counter() - started, "out": str(args.out)}))
    return 0
