"""The paper's local-minima study: ``python -m pipelines.local_minima [--cycles 12 --episodes 32 --sessions 5]``.

A static obstacle sits on the straight line from the start (0, 0) to the goal
(10, 0): far from the start (easy, at 6 m) or close to it (challenging, at 2 m),
the same in every training episode. Sessions train with a constant lambda_v (the
schedule's end value) or with the increasing schedule, and the collision rate of
the training episodes is recorded per cycle. Paper (Fig. 6): in the challenging
case the constant schedule ends with about 80 % collisions and the increasing one
lower; both near zero in the easy case. Writes ``results/local_minima.png`` and
``results/local_minima.json``. A stop-gap until the study runs through the
tracked pipeline.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from safenav.ensemble import EnsembleConfig
from safenav.sim import EnvConfig
from safenav.training import TrainConfig, train_session

CASES = {"easy": 6.0, "challenging": 2.0}  # obstacle distance from the start (m)
GOAL = (10.0, 0.0)


def episode_options(case: str) -> dict:
    x = CASES[case]
    return {"robot_position": [0.0, 0.0], "robot_goal": list(GOAL), "pedestrian_position": [x, 0.0],
            "pedestrian_goal": [x, 0.0]}  # fmt: skip


def run_session(case: str, schedule: str, seed: int, cycles: int, episodes: int, train_steps: int,
                lambda_start: float, lambda_end: float) -> dict:  # fmt: skip
    import torch

    torch.set_num_threads(1)
    start = lambda_end if schedule == "constant" else lambda_start
    config = TrainConfig(num_cycles=cycles, episodes_per_cycle=episodes, train_steps_per_cycle=train_steps,
                         lambda_var_start=start, lambda_var_end=lambda_end)  # fmt: skip
    result = train_session(seed, EnvConfig(pedestrian="static"), EnsembleConfig(), config,
                           episode_options=episode_options(case))  # fmt: skip
    return {"case": case, "schedule": schedule, "seed": seed,
            "collision_rate": [c["collision_rate"] for c in result.cycles],
            "goal_rate": [c["goal_rate"] for c in result.cycles]}  # fmt: skip


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=12)
    parser.add_argument("--episodes", type=int, default=32, help="training episodes per cycle")
    parser.add_argument("--train-steps", type=int, default=100)
    parser.add_argument("--sessions", type=int, default=5, help="seeds per case and schedule")
    parser.add_argument("--lambda-start", type=float, default=-50000.0)
    parser.add_argument("--lambda-end", type=float, default=200.0)
    parser.add_argument("--n-jobs", type=int, default=-1)
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    from joblib import Parallel, delayed

    jobs = [(case, schedule, seed) for case in CASES for schedule in ("constant", "increasing")
            for seed in range(args.sessions)]  # fmt: skip
    runs = Parallel(n_jobs=args.n_jobs)(
        delayed(run_session)(
            case, schedule, seed, args.cycles, args.episodes, args.train_steps, args.lambda_start, args.lambda_end
        )  # fmt: skip
        for case, schedule, seed in jobs
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    summary = {}
    for ax, case in zip(axes, CASES, strict=True):
        for schedule, color in (("constant", "tab:blue"), ("increasing", "tab:red")):
            rates = np.array([r["collision_rate"] for r in runs if r["case"] == case and r["schedule"] == schedule])
            mean = rates.mean(axis=0)
            ci = 1.96 * rates.std(axis=0, ddof=1) / np.sqrt(len(rates)) if len(rates) > 1 else 0 * mean
            cycles = np.arange(len(mean))
            label = f"lambda_v = {args.lambda_end:g} constant" if schedule == "constant" else (
                f"lambda_v {args.lambda_start:g} -> {args.lambda_end:g}")  # fmt: skip
            ax.plot(cycles, mean, color=color, label=label)
            ax.fill_between(cycles, np.clip(mean - ci, 0, 1), np.clip(mean + ci, 0, 1), color=color, alpha=0.2)
            summary[f"{case}/{schedule}"] = {"final_collision_rate_mean": float(mean[-1]),
                                             "final_collision_rate_ci95": float(ci[-1]),
                                             "sessions": len(rates)}  # fmt: skip
        if case == "challenging":
            ax.axhline(0.8, color="tab:blue", ls=":", lw=1, label="paper: constant ends ~80 %")
        ax.set_title(f"{case}: obstacle {CASES[case]:g} m from the start, goal at 10 m")
        ax.set_xlabel("training cycle")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("collision rate of training episodes")
    fig.suptitle(f"Escaping local minima: mean of {args.sessions} sessions (band: 95 % CI)")
    fig.tight_layout()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out_dir / "local_minima.png", dpi=100)
    plt.close(fig)
    report = {"args": {k: str(v) for k, v in vars(args).items()}, "summary": summary, "runs": runs}
    (args.out_dir / "local_minima.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return report


if __name__ == "__main__":
    main()
