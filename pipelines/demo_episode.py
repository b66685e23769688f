"""Draw episodes of the environment: the same crossing with each pedestrian policy.

    python -m pipelines.demo_episode --out docs/episode.png [--seed 3]

The robot drives straight for its goal (``goal_seeking_action``), so the figure
shows the pedestrian policies, not a learned agent: the RVO pedestrian gives way,
the non-cooperative one walks into the robot.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import safenav  # noqa: E402
from safenav.baselines import goal_seeking_action  # noqa: E402
from safenav.render import plot_episode, record_episode  # noqa: E402

POLICIES = ("rvo", "noncooperative", "static")


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/episode.png"), help="PNG to write")
    parser.add_argument("--seed", type=int, default=3, help="episode seed (the same crossing for every policy)")
    args = parser.parse_args(argv)
    fig, axes = plt.subplots(1, len(POLICIES), figsize=(6 * len(POLICIES), 6))
    for ax, policy in zip(axes, POLICIES, strict=True):
        env = gym.make(safenav.ENV_ID, pedestrian=policy)
        record = record_episode(env, goal_seeking_action, seed=args.seed)
        outcome = "collision" if record.collision else "goal" if record.goal_reached else "timeout"
        plot_episode(record, ax=ax, title=f"pedestrian: {policy} -> {outcome} ({record.num_steps * record.dt:.1f} s)")
    fig.suptitle(
        f"safenav/PedestrianAvoidance-v0, seed {args.seed}: a goal-seeking robot (orange) and a pedestrian (blue)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
