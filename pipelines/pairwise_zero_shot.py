"""Zero-shot transfer of the pairwise estimator: a one-pedestrian session's ensemble driving crowds.

    python -m pipelines.pairwise_zero_shot [--seed 100] [--budget quick] [--episodes 50] [--crowd 5]
        [--pedestrians rvo,labrvo] [--out results/crowd]

Trains one session with one pedestrian (the project's default environment, ``rvo`` pedestrian) at the
budget ``conf/budget/<budget>.yaml`` (its ``num_cycles``, ``episodes_per_cycle`` and
``train_steps_per_cycle``; the paper's cost weights and lambda_v schedule), then, with no retraining, rolls
out three agents on the same ``--episodes`` episodes (env seed ``--seed``) of each pedestrian policy, with
one pedestrian and with ``--crowd`` pedestrians (the env's crowd reset: CrowdNav's circle crossing):

- ``aware``: the MPC at the evaluation lambda_v (the schedule's end, 200) over the
  :class:`~safenav.agent.estimators.pairwise.PairwiseEstimator` around the session's ensemble (the ensemble
  itself with one pedestrian);
- ``unaware``: the same with lambda_v = 0;
- ``goal_seeker``: :func:`~safenav.agent.baselines.goal_seeking_action`; the estimator still judges its
  steps, so its summed variance is the aware model's along the goal-seeker's path.

Writes ``pairwise_zero_shot.csv`` and ``pairwise_zero_shot.md`` into ``--out``. These are tuning-seed
numbers at a small budget, for choosing a design, not a study's held-out result.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

import torch
import yaml

from pipelines.crowd_common import GoalSeeker, seeded_agent
from pipelines.planning.config import ROOT
from safenav.agent.estimators.pairwise import PairwiseEstimator
from safenav.agent.mpc import CostWeights
from safenav.env.sim import EnvConfig
from safenav.training import EpisodeBatch, TrainConfig, rollout, train_session

AGENTS = ("aware", "unaware", "goal_seeker")
COLUMNS = ("pedestrian", "num_pedestrians", "agent", "collision_rate", "goal_rate", "timeout_rate")
COLUMNS += ("time_to_goal", "uncertainty_sum_var", "episodes")


def evaluate(base, env: EnvConfig, agent_name: str, episodes: int, seed: int, lambda_var: float) -> EpisodeBatch:
    n = env.num_pedestrians
    estimator = base if n == 1 else PairwiseEstimator.wrap(base, n)
    weights = CostWeights(0.0 if agent_name == "unaware" else lambda_var)
    # One dropout stream per evaluation, the same for every agent: the agents differ by their weights only.
    agent = seeded_agent(estimator, weights, episodes, seed, env.robot_speed, env.dt)
    return rollout(GoalSeeker(agent) if agent_name == "goal_seeker" else agent, env, episodes, seed=seed)


def paired(aware: EpisodeBatch, unaware: EpisodeBatch) -> tuple[int, int]:
    """Episodes where only the aware agent collided, and only the unaware one."""
    return int((aware.collision & ~unaware.collision).sum()), int((unaware.collision & ~aware.collision).sum())


def commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=100, help="session seed and evaluation env seed (tuning: 100+)")
    parser.add_argument("--budget", default="quick", help="a file of conf/budget/")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--crowd", type=int, default=5, help="pedestrians of the crowd")
    parser.add_argument("--pedestrians", default="rvo,labrvo", help="pedestrian policies, comma-separated")
    parser.add_argument("--out", type=Path, default=Path("results/crowd"))
    args = parser.parse_args(argv)
    budget_file = ROOT / "conf" / "budget" / f"{args.budget}.yaml"
    if not budget_file.is_file():
        names = sorted(p.stem for p in budget_file.parent.glob("*.yaml"))
        parser.error(f"unknown budget {args.budget!r}; valid: {names}")
    budget = yaml.safe_load(budget_file.read_text())
    train = TrainConfig(
        num_cycles=budget["num_cycles"],
        episodes_per_cycle=budget["episodes_per_cycle"],
        train_steps_per_cycle=budget["train_steps_per_cycle"],
    )
    torch.set_num_threads(1)
    started = time.perf_counter()
    session = train_session(
        args.seed, EnvConfig(), config=train, on_cycle=lambda c, m: print(f"cycle {c}: {m['collision_rate']:.3f}")
    )
    train_seconds = time.perf_counter() - started
    base = session.ensemble.eval()
    lambda_var = train.schedule.end
    rows, pairs = [], {}
    for pedestrian in [p.strip() for p in args.pedestrians.split(",") if p.strip()]:
        for n in (1, args.crowd):
            env = EnvConfig(num_pedestrians=n, pedestrian=pedestrian)
            batches = {name: evaluate(base, env, name, args.episodes, args.seed, lambda_var) for name in AGENTS}
            pairs[pedestrian, n] = paired(batches["aware"], batches["unaware"])
            for name, batch in batches.items():
                metrics = batch.metrics()
                rows.append({"pedestrian": pedestrian, "num_pedestrians": n, "agent": name, **metrics})
                print(pedestrian, n, name, {k: round(metrics[k], 4) for k in COLUMNS[3:]})
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "pairwise_zero_shot.csv", "w", newline="") as file:
        writer = csv.DictWriter(file, COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    command = "python -m pipelines.pairwise_zero_shot " + " ".join(argv if argv is not None else sys.argv[1:])
    (args.out / "pairwise_zero_shot.md").write_text(
        report(rows, pairs, session.cycles[-1], args, command.strip(), train_seconds)
    )


def report(rows, pairs, last_cycle, args, command: str, train_seconds: float) -> str:
    lines = [
        f"# Zero-shot transfer of the pairwise estimator (tuning seeds, {args.budget} budget)",
        "",
        f"Made by `{command}` at commit `{commit()}`.",
        "",
        f"**Tuning-seed, {args.budget}-budget numbers**, for choosing a design (issue 26), not a held-out result: one "
        f"training session (seed {args.seed}, one `rvo` pedestrian, the project's default environment and the "
        f"budget `conf/budget/{args.budget}.yaml`; its last cycle collided in {last_cycle['collision_rate']:.3f} of its "
        f"episodes; {train_seconds:.0f} s on one thread), then no retraining: the same ensemble drives "
        f"{args.episodes} episodes (env seed {args.seed}) of each pedestrian policy with one pedestrian and with "
        f"{args.crowd} (the env's crowd reset, CrowdNav's circle crossing). With {args.crowd} pedestrians the "
        "estimator is `safenav.agent.estimators.pairwise` around the session's ensemble: each present slot judged "
        "by the one-pedestrian model, composed per sample and primitive as 1 - prod(1 - p_i), one dropout mask per "
        "sample for all the pedestrians of an episode.",
        "",
        "- `aware`: lambda_v = 200 (the schedule's end, the evaluation value); `unaware`: lambda_v = 0; both "
        "lambda_c = 25, lambda_g = 2.",
        "- `goal_seeker`: `safenav.agent.baselines.goal_seeking_action`; its variance is the estimator's on its steps.",
        "- `sum var`: the mean over decisions of the variance of P_coll summed over the 11 primitives.",
        "- Every agent meets the same episode starts; the pedestrians see the robot and react to it (the env's "
        "visible robot), so later states differ.",
        "",
        "| pedestrian | N | agent | collision | goal | timeout | time to goal (s) | sum var |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['pedestrian']} | {r['num_pedestrians']} | {r['agent']} | {r['collision_rate']:.2f} | "
            f"{r['goal_rate']:.2f} | {r['timeout_rate']:.2f} | {r['time_to_goal']:.2f} | {r['uncertainty_sum_var']:.4f} |"
        )
    lines += ["", "Collisions paired by episode (aware against unaware):", ""]
    for (pedestrian, n), (only_aware, only_unaware) in pairs.items():
        lines.append(
            f"- {pedestrian}, N = {n}: only the aware agent collided in {only_aware}, only the unaware one in "
            f"{only_unaware} of {args.episodes}."
        )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
