"""Choosing the crowd agent's design on tuning seeds: the pairwise, flat and set-input estimators, each trained.

    python -m pipelines.crowd_designs [--seeds 100,101,102] [--designs pairwise,flat,deepset] [--crowd 5]
        [--cycles 40] [--episodes-per-cycle 256] [--train-steps 100] [--episodes 200] [--jobs 2]
        [--out results/diagnosis/crowd]

Every design is an estimator over a crowd of ``--crowd`` pedestrians, judged on crowd episodes half in the
environment's crowd (CrowdNav's circle crossing around the robot's path) and half in CrowdNav's square crossing
carried into the same geometry (:func:`pipelines.crowd_common.crowd_episodes`). The two designs trained in crowds
(flat, deepset) train on such episodes too, by the paper's observe-act-train loop
(:func:`~pipelines.crowd_common.train_crowd_session`) at the chosen settings (``conf/setting/chosen.yaml``:
the lab's RVO pedestrian ``labrvo`` at dt = 0.2 s, the horizon label, lambda_v rising from -500 to 200) and the
chosen size (``--cycles`` x ``--episodes-per-cycle`` x ``--train-steps``):

- ``pairwise``: :mod:`safenav.agent.estimators.pairwise` around the LSTM ensemble trained with **one** pedestrian
  (zero-shot transfer: no weight sees a crowd);
- ``flat``: the LSTM ensemble trained in the crowd on the whole observation (``6 N + 2`` floats, slots nearest
  first), no structure over the slots;
- ``deepset``: :mod:`safenav.agent.estimators.deepset` trained in the crowd (a permutation-invariant encoder
  over the present slots, summed, into the LSTM).

Each design trains an aware session and an unaware one (lambda_v = 0 throughout, as the paper's baseline). Both
then drive the same ``--episodes`` crowd episodes (env seed ``10000 + seed``) under the paper's four conditions
and clean, corrupting every pedestrian's slot (scope ``each``), aware at the schedule's end (lambda_v = 200).
The goal-seeker drives the clean episodes too. On the aware agent's clean episodes the fixed-state measure
(:func:`~pipelines.crowd_common.crowd_fixed_state`: the same states, clean and corrupted, the same dropout masks)
gives each condition's AUROC and ratio of the summed variance.

**The rule, fixed before the run.** Among the designs whose fixed-state AUROC, averaged over the four
conditions and the seeds, is at least 0.6, the chosen design is the one whose aware agent collides least on
clean crowds (mean over seeds); when none reaches 0.6, the one with the highest mean AUROC. The losers' numbers
stay in the tables. These are tuning seeds (100 and up): the crowd study's held-out seeds take no part.

Writes ``designs.csv`` (one row per seed, design, model and condition), ``detection.csv`` (fixed-state, one row
per seed, design and condition), ``sessions.csv`` (training time and last cycle of every session) and
``designs.md`` into ``--out``, with the commit and the hash of the code they ran.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from joblib import Parallel, delayed
from scipy.stats import binomtest

from pipelines.crowd_common import (
    CONDITIONS,
    DESIGNS,
    LAMBDA_END,
    MODELS,
    NOVEL,
    GoalSeeker,
    crowd_estimator,
    crowd_fixed_state,
    crowd_rollout,
    env_config,
    estimator_config,
    seeded_agent,
    train_config,
    train_crowd_session,
)
from pipelines.planning.config import ROOT, ConfigError, check_output_location
from safenav.agent.mpc import CostWeights
from safenav.env.novelty import NOVEL_CONDITIONS

#: The rule's AUROC bar (module docstring).
AUROC_BAR = 0.6
CODE_FILES = (
    "pipelines/crowd_designs.py",
    "pipelines/crowd_common.py",
    "safenav/training.py",
    "safenav/detection.py",
    "safenav/agent/ensemble.py",
    "safenav/agent/estimator.py",
    "safenav/agent/estimators/deepset.py",
    "safenav/agent/estimators/pairwise.py",
    "safenav/agent/policy.py",
    "safenav/agent/mpc.py",
    "safenav/env/sim.py",
    "safenav/env/layouts.py",
    "safenav/env/environment.py",
    "safenav/env/pedestrians.py",
    "safenav/env/novelty.py",
    "safenav/env/orca.py",
)


def run_session(seed: int, design: str, model: str, crowd: int, size: tuple[int, int, int]) -> dict[str, Any]:
    torch.set_num_threads(1)
    env = env_config(1 if design == "pairwise" else crowd)
    started = time.perf_counter()
    result = train_crowd_session(seed, env, estimator_config(design, crowd), train_config(model, *size))
    seconds = time.perf_counter() - started
    last = result.cycles[-1]
    return {
        "seed": seed,
        "design": design,
        "model": model,
        "seconds": seconds,
        "num_pedestrians": env.num_pedestrians,
        "last_collision_rate": last["collision_rate"],
        "last_goal_rate": last["goal_rate"],
        "state": {k: v.clone() for k, v in result.ensemble.state_dict().items()},
        "config": result.ensemble.config,
    }


def evaluate(seed: int, design: str, sessions: dict[str, dict], crowd: int, episodes: int) -> dict[str, Any]:
    """Every model of one design and seed under every condition, and the fixed-state detection."""
    torch.set_num_threads(1)
    env, env_seed = env_config(crowd), 10_000 + seed
    rows, batches = [], {}
    agents = [(m, sessions[m]) for m in MODELS] + [("goal_seeker", sessions["aware"])]
    for model, session in agents:
        estimator = crowd_estimator(session, crowd)
        for condition in CONDITIONS if model != "goal_seeker" else ("clean",):
            weights = CostWeights(LAMBDA_END if model != "unaware" else 0.0)
            agent = seeded_agent(estimator, weights, episodes, env_seed, env.robot_speed, env.dt)
            driver = GoalSeeker(agent) if model == "goal_seeker" else agent
            batch = crowd_rollout(driver, env, episodes, env_seed, NOVEL_CONDITIONS[condition])
            batches[model, condition] = batch
            rows.append({"seed": seed, "design": design, "model": model, "condition": condition, **batch.metrics()})
    clean = batches["aware", "clean"]
    found = crowd_fixed_state(crowd_estimator(sessions["aware"], crowd), clean, env_seed)
    detection = [
        {"seed": seed, "design": design, "condition": c, "auroc": r.auroc, "ratio": r.ratio, "clean": r.clean.mean()}
        for c, r in found.items()
    ]
    collisions = {key: b.collision.copy() for key, b in batches.items()}
    return {"rows": rows, "detection": detection, "collisions": collisions}


def _list(text: str, valid, what: str, parse=str) -> list:
    items = [t.strip() for t in text.split(",") if t.strip()]
    try:
        values = [parse(t) for t in items]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be comma-separated, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"no {what} given in {text!r}")
    bad = [v for v in values if valid is not None and v not in valid]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown {what} {bad}; valid: {', '.join(valid)}")
    return values


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _seeds(text: str) -> list[int]:
    seeds = _list(text, None, "seeds", int)
    if any(s < 100 for s in seeds):
        raise argparse.ArgumentTypeError(f"tuning seeds are 100 and up (0-99 are held out), got {seeds}")
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"each seed once, got {seeds}")
    return seeds


def _crowd(text: str) -> int:
    value = _positive(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"a crowd has at least 2 pedestrians, got {text!r}")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pipelines.crowd_designs", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=_seeds, default=[100, 101, 102], help="tuning seeds (100 and up)")
    p.add_argument(
        "--designs",
        type=lambda t: _list(t, DESIGNS, "designs"),
        default=list(DESIGNS),
        help=f"comma-separated, of {', '.join(DESIGNS)}",
    )
    p.add_argument("--crowd", type=_crowd, default=5, help="pedestrians of the crowd")
    p.add_argument("--cycles", type=_positive, default=40)
    p.add_argument("--episodes-per-cycle", type=_positive, default=256)
    p.add_argument("--train-steps", type=_positive, default=100)
    p.add_argument("--episodes", type=_positive, default=200, help="evaluation episodes per condition")
    p.add_argument("--jobs", type=_positive, default=2, help="parallel workers (joblib)")
    p.add_argument("--out", type=Path, default=None, help="results folder (default results/diagnosis/crowd)")
    return p


#: The folder of the committed design choice, which only the run of the defaults writes.
COMMITTED_OUT = ROOT / "results" / "diagnosis" / "crowd"


def check_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.Namespace:
    """Refuse, before any work, an output folder that cannot be written, and a run with other settings than the
    committed one's into its folder."""
    args.out = COMMITTED_OUT if args.out is None else args.out
    try:
        check_output_location(args.out, "results folder")
    except ConfigError as err:
        p.error(str(err))
    changed = sorted(k for k, v in vars(args).items() if k not in ("out", "jobs") and v != p.get_default(k))
    if changed and args.out.resolve() == COMMITTED_OUT.resolve():
        name = changed[0]
        p.error(
            f"--{name.replace('_', '-')} {getattr(args, name)} differs from the committed design run, and "
            f"{COMMITTED_OUT.relative_to(ROOT)} holds that run: give another --out"
        )
    return args


def paired(aware: np.ndarray, unaware: np.ndarray) -> tuple[int, int, float]:
    """Episodes only the aware agent collided in, only the unaware one, and McNemar's exact two-sided p."""
    b, c = int((aware & ~unaware).sum()), int((unaware & ~aware).sum())
    return b, c, (binomtest(b, b + c, 0.5).pvalue if b + c else 1.0)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, list(rows[0]), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})


def choose(detection: list[dict], rows: list[dict], designs: list[str]) -> tuple[str, dict, dict]:
    """The rule of the module docstring: (the chosen design, mean AUROC by design, aware clean collisions)."""
    mean_auroc = {d: float(np.mean([r["auroc"] for r in detection if r["design"] == d])) for d in designs}
    collide = {
        d: float(
            np.mean(
                [
                    r["collision_rate"]
                    for r in rows
                    if r["design"] == d and r["model"] == "aware" and r["condition"] == "clean"
                ]
            )
        )
        for d in designs
    }
    passing = [d for d in designs if mean_auroc[d] >= AUROC_BAR]
    chosen = min(passing, key=collide.get) if passing else max(designs, key=mean_auroc.get)
    return chosen, mean_auroc, collide


def main(argv: list[str] | None = None) -> Path:
    p = parser()
    args = check_args(p, p.parse_args(argv))
    from pipelines.reporting.provenance import files_version
    from pipelines.running.tracking import git_commit

    commit, code = git_commit(ignore=("results",)), files_version(CODE_FILES)
    size = (args.cycles, args.episodes_per_cycle, args.train_steps)
    tasks = [(s, d, m) for s in args.seeds for d in args.designs for m in MODELS]
    print(f"{len(tasks)} sessions of {size[0]} x {size[1]} x {size[2]} on {args.jobs} workers", flush=True)
    started = time.perf_counter()
    sessions = Parallel(n_jobs=args.jobs, verbose=5)(
        delayed(run_session)(s, d, m, args.crowd, size) for s, d, m in tasks
    )
    by_key = {(r["seed"], r["design"], r["model"]): r for r in sessions}
    evaluations = Parallel(n_jobs=args.jobs, verbose=5)(
        delayed(evaluate)(s, d, {m: by_key[s, d, m] for m in MODELS}, args.crowd, args.episodes)
        for s in args.seeds
        for d in args.designs
    )
    wall = time.perf_counter() - started
    rows = [r for e in evaluations for r in e["rows"]]
    detection = [r for e in evaluations for r in e["detection"]]
    session_rows = [{k: v for k, v in r.items() if k not in ("state", "config")} for r in sessions]
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "designs.csv", rows)
    write_csv(args.out / "detection.csv", detection)
    write_csv(args.out / "sessions.csv", session_rows)
    command = "python -m pipelines.crowd_designs " + " ".join(argv if argv is not None else sys.argv[1:])
    text = report(args, rows, detection, session_rows, evaluations, command.strip(), commit, code, wall)
    (args.out / "designs.md").write_text(text)
    print(text)
    return args.out


def report(args, rows, detection, sessions, evaluations, command, commit, code, wall) -> str:
    designs, n_seeds = list(args.designs), len(args.seeds)

    def mean(values) -> float:
        return float(np.mean(list(values)))

    def metric(design, model, condition, key) -> float:
        return mean(r[key] for r in rows if (r["design"], r["model"], r["condition"]) == (design, model, condition))

    chosen, mean_auroc, collide = choose(detection, rows, designs)
    lines = [
        f"# The crowd agent's design, on tuning seeds ({args.crowd} pedestrians)",
        "",
        f"Made by `{command}` at commit `{commit}`, code hash `{code}` (the files of "
        "`pipelines.crowd_designs.CODE_FILES`), in {:.1f} min on {} workers.".format(wall / 60, args.jobs),
        "",
        f"Tuning seeds {', '.join(map(str, args.seeds))}: for choosing a design, not a held-out result. Each design "
        f"trains an aware and an unaware session per seed ({args.cycles} cycles x {args.episodes_per_cycle} episodes "
        f"x {args.train_steps} training steps; `labrvo` pedestrians, dt = 0.2 s, horizon label, lambda_v from -500 "
        f"to 200 for aware: the chosen settings), then drives {args.episodes} crowd episodes per condition (the "
        "same starts for every design and model). The module docstring of `pipelines/crowd_designs.py` gives the "
        "designs and the rule, which was written before this run.",
        "",
        "## The rule's inputs and its choice",
        "",
        "| design | trained with | fixed-state AUROC (mean of 4) | aware clean collision | aware clean goal "
        "| unaware clean collision | unaware clean goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for d in designs:
        trained = "1 pedestrian" if d == "pairwise" else f"{args.crowd} pedestrians"
        lines.append(
            f"| {d} | {trained} | {mean_auroc[d]:.3f} | {collide[d]:.3f} | {metric(d, 'aware', 'clean', 'goal_rate'):.3f} "
            f"| {metric(d, 'unaware', 'clean', 'collision_rate'):.3f} | {metric(d, 'unaware', 'clean', 'goal_rate'):.3f} |"
        )
    passing = [d for d in designs if mean_auroc[d] >= AUROC_BAR]
    lines += [
        "",
        f"**Chosen: `{chosen}`** ("
        + (
            f"of the designs with mean AUROC >= {AUROC_BAR} ({', '.join(passing)}), the fewest aware collisions"
            if passing
            else f"no design reaches a mean AUROC of {AUROC_BAR}: the highest mean AUROC"
        )
        + ").",
        "",
        f"Goal-seeker on the same clean episodes: collision {mean(r['collision_rate'] for r in rows if r['model'] == 'goal_seeker'):.3f}, "
        f"goal {mean(r['goal_rate'] for r in rows if r['model'] == 'goal_seeker'):.3f} (mean over designs and seeds: "
        "its episodes are the same for every design).",
        "",
        "## Fixed-state detection (aware model, its clean episodes; mean over seeds)",
        "",
        "| design | "
        + " | ".join(f"{c} AUROC" for c in NOVEL)
        + " | "
        + " | ".join(f"{c} ratio" for c in NOVEL)
        + " |",
        "|---|" + "---|" * (2 * len(NOVEL)),
    ]
    for d in designs:
        au = [mean(r["auroc"] for r in detection if (r["design"], r["condition"]) == (d, c)) for c in NOVEL]
        ra = [mean(r["ratio"] for r in detection if (r["design"], r["condition"]) == (d, c)) for c in NOVEL]
        lines.append(
            f"| {d} | " + " | ".join(f"{a:.3f}" for a in au) + " | " + " | ".join(f"{x:.2f}" for x in ra) + " |"
        )
    lines += [
        "",
        f"## On policy: collisions by condition, aware against unaware paired by episode ({n_seeds} seeds x {args.episodes} episodes)",
        "",
        "`only aware / only unaware` counts the episodes where one model collided and the other did not; p is "
        "McNemar's exact two-sided test over them (uncorrected).",
        "",
        "| design | condition | aware collision | unaware collision | aware goal | unaware goal | sum var aware "
        "| only aware / only unaware | p |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for d in designs:
        for c in CONDITIONS:
            aware = np.concatenate([e["collisions"]["aware", c] for e in evaluations if e["rows"][0]["design"] == d])
            unaware = np.concatenate(
                [e["collisions"]["unaware", c] for e in evaluations if e["rows"][0]["design"] == d]
            )
            b, cc, p = paired(aware, unaware)
            lines.append(
                f"| {d} | {c} | {metric(d, 'aware', c, 'collision_rate'):.3f} | {metric(d, 'unaware', c, 'collision_rate'):.3f} "
                f"| {metric(d, 'aware', c, 'goal_rate'):.3f} | {metric(d, 'unaware', c, 'goal_rate'):.3f} "
                f"| {metric(d, 'aware', c, 'uncertainty_sum_var'):.4f} | {b} / {cc} | {p:.3g} |"
            )
    lines += [
        "",
        "## Sessions (one thread each; median seconds over seeds)",
        "",
        "| design | model | pedestrians | median s | last cycle collision (mean) | last cycle goal (mean) |",
        "|---|---|---|---|---|---|",
    ]
    for d in designs:
        for m in MODELS:
            sel = [s for s in sessions if (s["design"], s["model"]) == (d, m)]
            lines.append(
                f"| {d} | {m} | {sel[0]['num_pedestrians']} | {np.median([s['seconds'] for s in sel]):.1f} "
                f"| {mean(s['last_collision_rate'] for s in sel):.3f} | {mean(s['last_goal_rate'] for s in sel):.3f} |"
            )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
