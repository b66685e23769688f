"""`make reproduce`: the paper's Table 1, collision comparison, local-minima and 1-D novelty results.

    python -m pipelines.reproduce [--budget paper|quick|smoke] [--seeds 20] [--n-jobs -1] [--out results]

1. One sweep, tracked in the MLflow experiment ``--study``: models aware and
   unaware x the five scenarios x ``--seeds`` seeds at ``--budget``.
2. The local-minima study and the 1-D novelty study (sizes by budget).
3. From the sweep's tracked runs: ``table1.{csv,md,tex}``, ``collisions.png``,
   ``claims.md``; from its seed-0 ensembles ``regional_uncertainty.png`` and
   ``trajectories.png``; and ``README.md`` (command, budget, commit, experiment,
   wall time, machine), all in ``--out`` and logged to the sweep's parent run.

At ``--budget paper`` this is hours of work on two cores; every finished job is
cached, so an interrupted run continues where it stopped. Bad arguments exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import pandas as pd

from pipelines import episode_figures, local_minima, novelty_1d, paper_results, sweep
from pipelines.config import ROOT, ConfigError, allows_external, check_output_location, compose_config
from pipelines.jobs import code_version, verified_bytes
from pipelines.tracking import git_commit

#: Local-minima study sizes per budget: cycles, episodes per cycle, train steps, sessions.
LOCAL_MINIMA = {"smoke": (2, 4, 3, 2), "quick": (6, 16, 50, 3), "paper": (12, 32, 100, 5)}
NOVELTY_STEPS = {"smoke": 100, "quick": 800, "paper": 1500}


def runs_table(outcome: dict) -> pd.DataFrame:
    """One row per evaluation run of the sweep (its run id, tags and eval metrics)."""
    rows = []
    for result in outcome["results"]:
        if result["kind"] != "evaluate":
            continue
        tags = result["tags"]
        row = {"run_id": result["run_id"], "config_hash": result["key"], "seed": int(tags["seed"]),
               "scenario": tags["scenario"], "model": tags["model"]}  # fmt: skip
        row.update({k.removeprefix("eval/"): v for k, v in result["metrics"].items()})
        rows.append(row)
    return pd.DataFrame(rows)


def draw_episode_figures(checked, out: Path) -> dict:
    """Figs. 3-4 from the seed-0 aware and unaware ensembles of the sweep."""
    from safenav.ensemble import load_ensemble
    from safenav.mpc import CostWeights

    trains = {(spec.job.model, spec.job.seed): spec for spec in checked.trains}
    aware, unaware = trains[("aware", 0)], trains[("unaware", 0)]
    job = aware.job
    weights = CostWeights(job.eval_lambda_var, job.train.lambda_coll, job.train.lambda_goal)
    aware_file, unaware_file = (
        verified_bytes(spec.cache_dir, "train", spec.key, "ensemble.pt") for spec in (aware, unaware)
    )
    return episode_figures.draw(load_ensemble(aware_file), load_ensemble(unaware_file), job.env, weights, out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="paper", help="smoke, quick or paper")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--n-jobs", type=int, default=-1)
    parser.add_argument("--study", default="paper")
    parser.add_argument("--out", type=Path, default=ROOT / "results")
    parser.add_argument("overrides", nargs="*", help="extra config overrides for the sweep (key=value)")
    args = parser.parse_args(argv)
    if args.budget not in LOCAL_MINIMA:
        print(f"error: unknown budget {args.budget!r}; valid: {sorted(LOCAL_MINIMA)}", file=sys.stderr)
        return 2
    if args.seeds < 2:
        print(f"error: --seeds must be at least 2 (confidence intervals need two), got {args.seeds}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    overrides = [f"budget={args.budget}", "model=aware,unaware", "+scenario=all", f"seed=range({args.seeds})",
                 f"study={args.study}", f"n_jobs={args.n_jobs}", *args.overrides]  # fmt: skip
    try:
        combos = sweep.expand_overrides(overrides)
        if combos:  # (an empty sweep: plan says so) --out first: plan creates the cache and tracking folders
            check_output_location(args.out, "--out", allows_external(compose_config(combos[0])))
        checked = sweep.plan(overrides)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"reproduce: {len(checked.jobs)} jobs at budget '{args.budget}' ({len(checked.trains)} training sessions)")
    code, outcome = sweep.run_reporting(checked, " ".join(overrides))
    if outcome is None:
        return code
    cycles, episodes, steps, sessions = LOCAL_MINIMA[args.budget]
    lm = local_minima.main(["--cycles", str(cycles), "--episodes", str(episodes), "--train-steps", str(steps),
                            "--sessions", str(sessions), "--n-jobs", str(args.n_jobs), "--out-dir", str(args.out)])  # fmt: skip
    n1d = novelty_1d.main(["--steps", str(NOVELTY_STEPS[args.budget]), "--out-dir", str(args.out)])
    runs = runs_table(outcome)
    runs.sort_values(["model", "scenario", "seed"]).to_csv(args.out / "runs.csv", index=False)
    paper_results.build(runs, lm, n1d, args.out)
    episode = draw_episode_figures(checked, args.out)
    wall = time.perf_counter() - started
    command = "python -m pipelines.reproduce " + " ".join(argv if argv is not None else sys.argv[1:])
    readme = f"""# Results

Made by `{command.strip()}` (`make reproduce` runs it at the paper budget).

- budget: `{args.budget}`; seeds: {args.seeds}; models: aware, unaware; scenarios: train, noise, dropped, mask_vel, mask_pos
- code: commit `{git_commit()}`; source hash `{code_version()}` (of `safenav/` and `pipelines/`, part of every cache key:
  a later commit with the same hash computes the same numbers)
- MLflow: experiment `{checked.settings["experiment"]}` in `{checked.settings["tracking_uri"]}`, parent run `{outcome["parent_run_id"]}`; every row of `runs.csv` names its run
- wall time: {wall / 60:.1f} min on {os.cpu_count()} cores ({platform.machine()}, Python {platform.python_version()})

Files: `table1.md` (`.csv`, `.tex`), `collisions.png`, `claims.md`, `local_minima.png`, `novelty_1d.png`,
`regional_uncertainty.png` and `trajectories.png` (seed-0 ensembles; episode: {episode["rule"]}, seed
{episode["seed"]}), `runs.csv`, and the JSON reports of the two side studies.
"""
    (args.out / "README.md").write_text(readme)
    from pipelines.tracking import Tracker

    tracker = Tracker(
        checked.settings["tracking_uri"], checked.settings["experiment"], checked.settings["artifact_root"]
    )
    for name in ("table1.csv", "table1.md", "table1.tex", "collisions.png", "claims.md", "README.md",
                 "local_minima.png", "local_minima.json", "novelty_1d.png", "novelty_1d.json", "runs.csv",
                 "regional_uncertainty.png", "trajectories.png"):  # fmt: skip
        tracker.client.log_artifact(outcome["parent_run_id"], str(args.out / name), "results")
    print((args.out / "claims.md").read_text())
    print(json.dumps({"wall_time_s": wall, "out": str(args.out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
