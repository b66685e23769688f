"""`make reproduce`: the paper's Table 1, collision comparison, local-minima and 1-D novelty results.

    python -m pipelines.reproduce [--budget paper|quick|smoke] [--seeds 20] [--n-jobs -1] [--out results]

Every study is a file of ``conf/studies/`` (its sweep overrides, seeds and budget
per size) and runs through :mod:`pipelines.sweep`, cached and tracked in its own
MLflow experiment:

- ``table1``: models aware and unaware x the five scenarios x ``--seeds`` seeds;
- ``local_minima``: the static-obstacle layouts x a constant and the increasing lambda_v;
- ``novelty_1d``: the 1-D regional-novelty sessions;
- ``gentle`` and ``noncooperative``: investigations of the claims that fail, Table 1 and
  the collision comparison with lambda_v from -500, and with a pedestrian that never yields;
- ``episode_label``: an investigation of the paper's episode label against our horizon label
  (unaware model, clean and noisy evaluations).

All studies are planned and checked before any runs. Then everything in ``--out``
is read back from the studies' FINISHED MLflow runs (only those of this run's jobs):
``table1.{csv,md,tex}``, ``collisions.png``, ``local_minima.{csv,png}``,
``novelty_1d.{csv,png}``, ``claims.md``, ``runs.csv``, ``learning.{csv,md}`` (trained against
untrained agents on the same episodes, :mod:`pipelines.learning`), and per investigation a folder
(``gentle/``, ``noncooperative/``) with its own table, figure, claims, runs and learning report; from the seed-0 ensembles ``regional_uncertainty.png``
and ``trajectories.png``; and ``README.md`` (command, budget, commit, experiments,
wall time, machine). Each study's parent run in MLflow gets its own files, claims.md and README.md.

Only ``--budget paper`` (with each study's own seed count) writes ``results/``, the
committed results; another budget writes ``results/<budget>/`` (git-ignored) and
its own MLflow experiments (``<experiment>_<budget>``), and ``--seeds`` at the paper
budget writes ``results/paper-<N>-seeds/``. Every table, claims file and figure
states its budget and seed counts.

At ``--budget paper`` this is hours of work on two cores; every finished job is
cached, so an interrupted run (Ctrl-C) continues where it stopped: it ends with one
line naming the command that resumes it. It prints its plan first: per study, the
jobs cached and to compute, and a time estimate. Bad arguments exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from pipelines import episode_figures, paper_results, sweep, tracking
from pipelines.checks import check_sweep
from pipelines.config import ROOT, ConfigError, allows_external, check_output_location, compose_config
from pipelines.jobs import code_version, verified_bytes

BUDGETS = ("paper", "quick", "smoke")
STUDIES_DIR = ROOT / "conf" / "studies"
#: The studies `make reproduce` runs, in order, and what each feeds.
STUDY_NAMES = ("table1", "local_minima", "novelty_1d", "gentle", "noncooperative", "episode_label",
               "diagnosis_estimator", "diagnosis_pedestrian", "diagnosis_lambda", "diagnosis_history",
               "diagnosis_budget", "diagnosis_chosen", "table1_chosen")  # fmt: skip
ROLES = ("paper", "investigation", "diagnosis")


@dataclass(frozen=True)
class Study:
    """One study file of ``conf/studies/``."""

    name: str
    experiment: str
    role: str
    sweep: tuple[str, ...]
    seeds: dict[str, int]
    budget: dict[str, tuple[str, ...]]
    #: the first seed: 0 for the reported studies, 100 for the diagnosis's tuning seeds
    seed_start: int = 0
    #: a diagnosis study's table: its title and the column its cells are told apart by (cell or budget)
    diagnosis: dict[str, str] | None = None

    def overrides(self, budget: str, seeds: int, n_jobs: int, extra: list[str]) -> list[str]:
        """The sweep's overrides for ``budget`` (its size, the sweep, the seeds, the experiment, then ``extra``)."""
        return [*self.budget[budget], *self.sweep, f"seed=range({self.seed_start},{self.seed_start + seeds})",
                f"study={self.experiment_for(budget)}", f"n_jobs={n_jobs}", *extra]  # fmt: skip

    def experiment_for(self, budget: str) -> str:
        """The MLflow experiment of this study at ``budget``: its own name at the paper budget, else suffixed."""
        return self.experiment if budget == "paper" else f"{self.experiment}_{budget}"


def load_study(name: str, folder: Path = STUDIES_DIR) -> Study:
    """``<folder>/<name>.yaml`` as a checked :class:`Study`; ConfigError naming the bad field."""
    path = folder / f"{name}.yaml"
    if not path.is_file():
        valid = sorted(p.stem for p in folder.glob("*.yaml"))
        raise ConfigError(f"no study {name!r} in {folder}; valid: {', '.join(valid)}")
    data = yaml.safe_load(path.read_text())
    fields = {"experiment", "role", "sweep", "seeds", "budget"}
    if not isinstance(data, dict) or not fields <= set(data) <= fields | {"seed_start", "diagnosis"}:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise ConfigError(f"{path}: a study has the keys {sorted(fields)} and optionally seed_start and diagnosis, "
                          f"got {got}")  # fmt: skip
    diagnosis = data.get("diagnosis")
    if (data["role"] == "diagnosis") != (diagnosis is not None) or (
        diagnosis is not None
        and not (
            isinstance(diagnosis, dict) and set(diagnosis) == {"title", "by"} and diagnosis["by"] in ("cell", "budget")
        )
    ):
        raise ConfigError(f"{path}: a study of role diagnosis (and only one) has diagnosis: {{title: ..., by: cell or "
                          f"budget}}, got {diagnosis!r}")  # fmt: skip
    seed_start = data.get("seed_start", 0)
    if isinstance(seed_start, bool) or not isinstance(seed_start, int) or seed_start < 0:
        raise ConfigError(f"{path}: seed_start must be an integer >= 0, got {seed_start!r}")
    if data["role"] not in ROLES:
        raise ConfigError(f"{path}: role {data['role']!r} is not one of {', '.join(ROLES)}")
    for key in ("seeds", "budget"):
        if not isinstance(data[key], dict) or set(data[key]) != set(BUDGETS):
            raise ConfigError(f"{path}: {key} must give a value for each budget {list(BUDGETS)}, got {data[key]!r}")
    for budget, seeds in data["seeds"].items():
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 2:
            raise ConfigError(f"{path}: seeds.{budget} must be an integer >= 2 (CIs need two), got {seeds!r}")
    lists = [data["sweep"], *data["budget"].values()]
    if not all(isinstance(v, list) and all(isinstance(o, str) for o in v) for v in lists):
        raise ConfigError(f"{path}: sweep and every budget entry must be lists of override strings")
    return Study(name, str(data["experiment"]), data["role"], tuple(data["sweep"]), dict(data["seeds"]),
                 {k: tuple(v) for k, v in data["budget"].items()}, seed_start, diagnosis)  # fmt: skip


def draw_episode_figures(plan: sweep.Plan, out: Path, stamp: str = "") -> dict:
    """Figs. 3-4 from the seed-0 aware and unaware ensembles of the sweep."""
    from safenav.ensemble import load_ensemble
    from safenav.mpc import CostWeights

    trains = {(spec.job.model, spec.job.seed): spec for spec in plan.trains}
    aware, unaware = trains[("aware", 0)], trains[("unaware", 0)]
    job = aware.job
    weights = CostWeights(job.eval_lambda_var, job.train.lambda_coll, job.train.lambda_goal)
    aware_file, unaware_file = (
        verified_bytes(spec.cache_dir, "train", spec.key, "ensemble.pt") for spec in (aware, unaware)
    )
    return episode_figures.draw(load_ensemble(aware_file), load_ensemble(unaware_file), job.env, weights, out, stamp)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="paper", help="smoke, quick or paper")
    parser.add_argument("--seeds", type=int, default=None,
                        help="seeds of the table1 study (default: its file's count for the budget, 20 at paper)")  # fmt: skip
    parser.add_argument("--n-jobs", type=int, default=-1)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where the results go (default: results/ at the paper budget and the studies' seed "
        "counts, results/<budget>/ for another budget, results/paper-<N>-seeds/ with --seeds)",
    )
    parser.add_argument("--demo", type=Path, default=None,
                        help="also draw the environment's demo figure (pipelines.demo_episode) here, after the checks")  # fmt: skip
    parser.add_argument("overrides", nargs="*", help="extra config overrides for every study (key=value)")
    return parser


COMMITTED = ROOT / "results"


def default_out(budget: str, seeds: int | None, table1_seeds: int) -> Path:
    """results/ for the paper budget at the studies' own seed counts only; any other run gets its own folder."""
    if budget != "paper":
        return COMMITTED / budget
    if seeds is not None and seeds != table1_seeds:
        return COMMITTED / f"paper-{seeds}-seeds"
    return COMMITTED


#: What the run is doing, for the one line Ctrl-C prints (see main).
_stage = {"now": "starting", "resume": "python -m pipelines.reproduce"}


def main(argv: list[str] | None = None) -> int:
    """:func:`reproduce`, ended by Ctrl-C with one line: where it was, that finished jobs are cached, how to resume."""
    try:
        return reproduce(argv)
    except KeyboardInterrupt:
        print(f"interrupted while {_stage['now']}; every finished job is cached: resume with {_stage['resume']}",
              file=sys.stderr, flush=True)  # fmt: skip
        return sweep.EXIT_INTERRUPTED


def reproduce(argv: list[str] | None = None) -> int:
    from pipelines.progress import plan_lines, shell_command

    raw = list(argv if argv is not None else sys.argv[1:])
    resume = shell_command("pipelines.reproduce", raw)
    _stage.update(now="checking the arguments", resume=resume)
    args = _parser().parse_args(argv)
    if args.budget not in BUDGETS:
        print(f"error: unknown budget {args.budget!r}; valid: {sorted(BUDGETS)}", file=sys.stderr)
        return 2
    other = [o for o in args.overrides if o.lstrip("+").startswith("budget=") and o.split("=", 1)[1] != args.budget]
    if other:  # the folder, experiments and stamps follow --budget: another budget would mislabel every result
        print(f"error: reproduce takes the budget as --budget NAME (here {args.budget!r}), not as the override "
              f"{other[0]}; valid: {sorted(BUDGETS)}", file=sys.stderr)  # fmt: skip
        return 2
    if args.seeds is not None and args.seeds < 2:
        print(f"error: --seeds must be at least 2 (confidence intervals need two), got {args.seeds}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    commit = tracking.git_commit(ignore=("results",))  # before the run rewrites results/
    plans: dict[str, sweep.Plan] = {}
    commands: dict[str, str] = {}
    seeds_of: dict[str, int] = {}
    try:
        studies = {name: load_study(name) for name in STUDY_NAMES}
        if args.out is None:
            args.out = default_out(args.budget, args.seeds, studies["table1"].seeds["paper"])
        elif args.budget != "paper" and args.out.expanduser().resolve() == COMMITTED.resolve():
            raise ConfigError(f"--out {args.out} holds the committed paper-budget results; budget {args.budget!r} "
                              f"writes to results/{args.budget}/ by default (leave out --out)")  # fmt: skip
        _stage["now"] = f"planning {len(studies)} studies"
        print(f"reproduce: planning {len(studies)} studies at budget '{args.budget}' (composing and checking every "
              f"job before any runs) -> {args.out}", flush=True)  # fmt: skip
        for name, study in studies.items():
            seeds = args.seeds if name == "table1" and args.seeds is not None else study.seeds[args.budget]
            overrides = study.overrides(args.budget, seeds, args.n_jobs, list(args.overrides))
            first = check_sweep(overrides)  # its size first: nothing is expanded before it is known
            check_output_location(args.out, "--out", allows_external(compose_config(first)))
            plans[name] = sweep.plan(overrides, prepare=False)  # every study checked before anything is made
            commands[name] = shell_command("pipelines.sweep", overrides)
            seeds_of[name] = seeds
        for plan in plans.values():
            sweep.prepare_outputs(plan)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, plan in plans.items():
        for line in plan_lines(name, plan):
            print(f"reproduce: {line}", flush=True)
    if args.demo is not None:
        _stage["now"] = "drawing the demo figure"
        from pipelines import demo_episode

        demo_episode.main(["--out", str(args.demo)])
    outcomes, walls = {}, {}
    for name, plan in plans.items():
        _stage["now"] = f"running study {name}"
        t0 = time.perf_counter()
        code, outcome = sweep.run_reporting(plan, commands[name].removeprefix("python -m pipelines.sweep "), resume=resume,
                                            label=name)  # fmt: skip
        if outcome is None:
            if code != sweep.EXIT_INTERRUPTED:  # an interruption has said so in its own line
                print(f"error: study {name} did not finish; run `{resume}` again to resume", file=sys.stderr)
            return code
        outcomes[name], walls[name] = outcome, time.perf_counter() - t0
        computed = sum(not r.get("cached", False) for r in outcome["results"])
        print(f"reproduce: study {name} done: {len(plan.jobs)} jobs ({computed} computed) in "
              f"{walls[name] / 60:.1f} min", flush=True)  # fmt: skip
    _stage["now"] = "writing the results (every job of every study has finished)"
    stamp = f"budget {args.budget}"
    written = aggregate_all(plans, args.out, args.budget)
    written += learning_all(plans, outcomes, args.out, args.budget)
    episode = draw_episode_figures(plans["table1"], args.out, f"{stamp}, seed-0 sessions of table1")
    wall = time.perf_counter() - started
    command = resume
    computed = {name: sum(not r.get("cached", False) for r in outcomes[name]["results"]) for name in plans}
    lines = [f"- `{name}` ({studies[name].role}): {len(plans[name].jobs)} jobs ({computed[name]} computed in this run, "
             f"the rest from the cache), {walls[name] / 60:.1f} min; MLflow "
             f"experiment `{plans[name].settings['experiment']}`, parent run `{outcomes[name]['parent_run_id']}`; "
             f"`{commands[name]}`" for name in plans]  # fmt: skip
    s = plans["table1"].settings
    per_study = ", ".join(f"{name} {n}" for name, n in seeds_of.items())
    readme = f"""# Results

Made by `{command.strip()}` (`make reproduce` runs it at the paper budget).

- budget: `{args.budget}`; seeds per study: {per_study}; studies (each a file of `conf/studies/`, run by the sweep):
{chr(10).join("  " + line for line in lines)}
- code: commit `{commit}`; job code hashes {", ".join(f"{k} `{code_version(k)}`" for k in ("train", "evaluate", "detect"))}
  (of `pipelines/runners.py` and the library modules each kind runs, part of every cache key: a commit
  with the same hashes computes the same numbers)
- MLflow store: `{_shown_uri(s["tracking_uri"])}`; every row of `runs.csv`, `local_minima.csv` and `novelty_1d.csv` names its run
- wall time: {wall / 60:.1f} min on {os.cpu_count()} cores ({platform.machine()}, Python {platform.python_version()});
  jobs found in the cache cost no time here

Files: {", ".join(f"`{n}`" for n in written)}; `regional_uncertainty.png` and `trajectories.png`
(seed-0 ensembles of `table1`; episode: {episode["rule"]}, seed {episode["seed"]}).
"""
    (args.out / "README.md").write_text(readme)
    from pipelines.tracking import Tracker

    for name, files in study_outputs(args.out).items():  # each study's outputs on its own parent run
        settings = plans[name].settings
        tracker = Tracker(settings["tracking_uri"], settings["experiment"], settings["artifact_root"])
        for path in files:
            folder = path.parent.relative_to(args.out)
            tracker.client.log_artifact(outcomes[name]["parent_run_id"], str(path),
                                        "results" if str(folder) == "." else f"results/{folder}")  # fmt: skip
    print((args.out / "claims.md").read_text())
    for name in plans:
        print(f"reproduce: {name}: {walls[name] / 60:.1f} min", flush=True)
    print(json.dumps({"wall_time_s": wall, "out": str(args.out)}))
    return 0


def _shown_uri(uri: str) -> str:
    """The tracking URI with the checkout's own path left out (no machine path goes into results/)."""
    return uri.replace(str(ROOT), "<checkout>")


def study_outputs(out: Path) -> dict[str, list[Path]]:
    """The files of ``out`` each study's parent run gets: its own, plus claims.md and README.md for all."""
    common = [out / "claims.md", out / "README.md"]
    own = {
        "table1": [out / n for n in ("table1.csv", "table1.md", "table1.tex", "collisions.png", "runs.csv",
                                     "regional_uncertainty.png", "trajectories.png", "learning.csv",
                                     "learning.md")],
        "local_minima": [out / "local_minima.csv", out / "local_minima.png"],
        "novelty_1d": [out / "novelty_1d.csv", out / "novelty_1d.png"],
        "gentle": sorted((out / "gentle").glob("*")),
        "noncooperative": sorted((out / "noncooperative").glob("*")),
        "episode_label": sorted((out / "episode_label").glob("*")),
        "table1_chosen": sorted((out / "chosen").glob("*")) + [out / "claims_stated_vs_chosen.md"],
        **{name: sorted((out / "diagnosis").glob(f"{name.removeprefix('diagnosis_')}.*")) + [out / "diagnosis" / "auroc.png"]
           for name in STUDY_NAMES if name.startswith("diagnosis_")},
    }  # fmt: skip
    return {name: [p for p in files + common if p.is_file()] for name, files in own.items()}


#: The studies whose sessions are checked against untrained agents, and where their report goes.
LEARNING_STUDIES = {"table1": ".", "gentle": "gentle", "noncooperative": "noncooperative",
                    "episode_label": "episode_label", "table1_chosen": "chosen"}  # fmt: skip


def learning_all(plans: dict[str, sweep.Plan], outcomes: dict[str, dict], out: Path, budget: str = "?") -> list[str]:
    """Each navigation study's trained agents against untrained ones (pipelines.learning): learning.{csv,md}."""
    from pipelines import learning

    written = []
    for name, folder in LEARNING_STUDIES.items():
        learning.run(plans[name], outcomes[name]["parent_run_id"])
        seeds = len({spec.job.seed for spec in plans[name].trains})
        title = (
            f"study `{name}` at budget `{budget}`, {seeds} seeds (experiment `{plans[name].settings['experiment']}`)"
        )
        learning.write(learning.load_episodes(plans[name]), out / folder, title)
        written.append("learning.md" if folder == "." else f"{folder}/learning.md")
    return written


def aggregate_all(plans: dict[str, sweep.Plan], out: Path, budget: str = "?") -> list[str]:
    """Read every study back from its FINISHED MLflow runs (this run's jobs only) and write ``out``."""
    from pipelines.aggregate import load_novelty_1d, load_runs, load_training_curves

    def source(name: str) -> tuple[str, str, set[str]]:
        s = plans[name].settings
        return s["tracking_uri"], s["experiment"], {spec.key for spec in plans[name].jobs}

    out.mkdir(parents=True, exist_ok=True)
    runs = load_runs(*source("table1")).assign(budget=budget)  # this plan's jobs only (by key): its budget
    runs.sort_values(["model", "scenario", "seed"]).to_csv(out / "runs.csv", index=False)
    curves = load_training_curves(*source("local_minima"))
    novelty, novelty_curves = load_novelty_1d(*source("novelty_1d"))
    paper_results.build(runs, curves, novelty, novelty_curves, out, budget=budget)
    written = ["table1.md", "table1.csv", "table1.tex", "collisions.png", "local_minima.png", "local_minima.csv",
               "novelty_1d.png", "novelty_1d.csv", "claims.md", "runs.csv"]  # fmt: skip
    for name, folder_name in (("gentle", "gentle"), ("noncooperative", "noncooperative"), ("table1_chosen", "chosen")):
        runs = load_runs(*source(name)).assign(budget=budget)
        folder = out / folder_name
        folder.mkdir(parents=True, exist_ok=True)
        runs.sort_values(["model", "scenario", "seed"]).to_csv(folder / "runs.csv", index=False)
        paper_results.build(runs, None, None, None, folder, budget=budget, study=name)
        written.append(f"{folder_name}/ (table1, collisions.png, claims.md, runs.csv)")
    folder = out / "episode_label"  # one model, two scenarios: no Table 1, only its runs (and learning.md)
    folder.mkdir(parents=True, exist_ok=True)
    load_runs(*source("episode_label")).assign(budget=budget).sort_values(["model", "scenario", "seed"]).to_csv(
        folder / "runs.csv", index=False
    )
    written.append("episode_label/runs.csv")
    written += diagnosis_all(plans, out, budget)
    written += table1_extras(plans, out, budget)
    return written


def table1_extras(plans: dict[str, sweep.Plan], out: Path, budget: str) -> list[str]:
    """Beside each Table 1 (stated, chosen): behaviour shifts and fixed-state detection; then both claim sets."""
    from pipelines import behaviour, comparison, diagnosis
    from pipelines.aggregate import load_runs

    written = []
    for name, folder in (("table1", out), ("table1_chosen", out / "chosen")):
        if name not in plans:
            continue
        s = plans[name].settings
        runs = load_runs(s["tracking_uri"], s["experiment"], {spec.key for spec in plans[name].jobs})
        stamp = f" (study `{name}`, budget `{budget}`)"
        if behaviour.write(runs, folder, stamp):
            written.append(str((folder / "behaviour.md").relative_to(out)))
        if plans[name].detections:
            rows = diagnosis.load(plans[name], s["tracking_uri"], s["experiment"])
            diagnosis.write(diagnosis.summarize(rows, "cell"), "cell", f"Fixed-state detection{stamp}",
                            folder / "detection")  # fmt: skip
            written.append(str((folder / "detection.md").relative_to(out)))
    if (out / "chosen" / "claims.md").is_file():
        departures = comparison.departures(ROOT / "conf" / "setting" / "chosen.yaml")
        comparison.write_side_by_side(out / "claims.md", out / "chosen" / "claims.md",
                                      out / "claims_stated_vs_chosen.md", departures)  # fmt: skip
        written.append("claims_stated_vs_chosen.md")
    return written


def diagnosis_all(plans: dict[str, sweep.Plan], out: Path, budget: str = "?") -> list[str]:
    """``out/diagnosis/``: one table per diagnosis study and the AUROC figure of them all (titles name ``budget``)."""
    from pipelines import diagnosis

    folder = out / "diagnosis"
    folder.mkdir(parents=True, exist_ok=True)
    frames, written = {}, []
    for name, plan in plans.items():
        study = load_study(name)
        if study.diagnosis is None:
            continue
        by = study.diagnosis["by"]
        rows = diagnosis.load(plan, plan.settings["tracking_uri"], plan.settings["experiment"])
        hypothesis = name.removeprefix("diagnosis_")
        rows.to_csv(folder / f"{hypothesis}_runs.csv", index=False)
        seeds = len({spec.job.seed for spec in plan.trains})
        title = f"{study.diagnosis['title']} (reproduce budget `{budget}`, {seeds} seeds)"
        diagnosis.write(diagnosis.summarize(rows, by), by, title, folder / hypothesis)
        frames[f"{study.diagnosis['title'].split(':')[0]}, budget {budget}"] = (rows, by)
        written.append(f"diagnosis/{hypothesis}.md")
    if frames:
        diagnosis.plot_auroc(frames, folder / "auroc.png")
        written.append("diagnosis/auroc.png")
    return written


if __name__ == "__main__":
    sys.exit(main())
