"""Environment throughput: single env (through gymnasium.make) and the vector env, RVO pedestrian, one thread.

Prints the figures and writes results/benchmarks/env_throughput.json. Each figure
is the median over repeated timed chunks measured in this one run; targets:
single env >= 10,000 steps/s, vector env >= 1,000,000 env-steps/s at 256 envs.
The vector env with the GA3C-CADRL pedestrian (one forward of its network per
step for all 256 episodes) is measured too when its converted weights exist
(``make ga3c``); it has no target.

    python benchmarks/env_throughput.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402  (sets the one-thread environment before numpy loads)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import safenav  # noqa: E402

N_ENVS = 256
SINGLE_TARGET = 10_000
VECTOR_TARGET = 1_000_000


def single_chunk(env, actions: np.ndarray) -> float:
    def run():
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return len(actions) / _common.timed(run)


def vector_chunk(env, actions: np.ndarray) -> float:
    def run():
        for a in actions:
            env.step(a)

    return actions.shape[0] * actions.shape[1] / _common.timed(run)


def ga3c_vector_rates(actions: np.ndarray, repeats: int) -> tuple[list[float], str | None]:
    """Env-steps/s of the vector env with the GA3C pedestrian, or no figures and why."""
    try:
        vector = safenav.PedestrianAvoidanceVectorEnv(N_ENVS, pedestrian="ga3c")
    except ValueError as err:  # no converted weights
        return [], str(err)
    vector.reset(seed=0)
    vector_chunk(vector, actions[:5])
    return [vector_chunk(vector, actions) for _ in range(repeats)], None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="rough total time budget")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    single = gym.make(safenav.ENV_ID, pedestrian="rvo")
    single.reset(seed=0)
    vector = safenav.PedestrianAvoidanceVectorEnv(N_ENVS, pedestrian="rvo")
    vector.reset(seed=0)
    single_actions = [int(a) for a in rng.integers(0, safenav.NUM_PRIMITIVES, 5_000)]
    vector_actions = rng.integers(0, safenav.NUM_PRIMITIVES, (200, N_ENVS))
    # Warm up, then size the repeats to the time budget; alternate the two so that
    # machine noise hits both alike.
    single_chunk(single, single_actions[:500])
    vector_chunk(vector, vector_actions[:20])
    per_round = len(single_actions) / single_chunk(single, single_actions)
    per_round += vector_actions.size / vector_chunk(vector, vector_actions)
    repeats = max(3, min(25, int(args.seconds / per_round)))
    single_rates, vector_rates = [], []
    for _ in range(repeats):
        single_rates.append(single_chunk(single, single_actions))
        vector_rates.append(vector_chunk(vector, vector_actions))
    ga3c_rates, ga3c_missing = ga3c_vector_rates(vector_actions[:50], repeats)
    figures = {
        "single_env_steps_per_s": _common.median(single_rates),
        "vector_env_steps_per_s": _common.median(vector_rates),
        "n_envs": N_ENVS,
        "pedestrian": "rvo",
        "threads": 1,
        "repeats": repeats,
        "single_env_steps_per_s_all": single_rates,
        "vector_env_steps_per_s_all": vector_rates,
        "ga3c_vector_env_steps_per_s": _common.median(ga3c_rates) if ga3c_rates else None,
        "ga3c_vector_env_steps_per_s_all": ga3c_rates,
        "ga3c_missing": ga3c_missing,
        "targets": {"single_env_steps_per_s": SINGLE_TARGET, "vector_env_steps_per_s": VECTOR_TARGET},
        "machine": _common.machine(),
    }
    path = _common.write("env_throughput", figures)
    print(
        f"single env (gymnasium.make, RVO): {figures['single_env_steps_per_s']:>12,.0f} steps/s   (target >= {SINGLE_TARGET:,})"
    )
    print(
        f"vector env ({N_ENVS} envs, RVO):    {figures['vector_env_steps_per_s']:>12,.0f} env-steps/s (target >= {VECTOR_TARGET:,})"
    )
    if ga3c_rates:
        print(f"vector env ({N_ENVS} envs, GA3C):   {figures['ga3c_vector_env_steps_per_s']:>12,.0f} env-steps/s")
    else:
        print(f"vector env ({N_ENVS} envs, GA3C): not measured: {ga3c_missing}")
    print(f"medians of {repeats} timed chunks each; written to {path}")


if __name__ == "__main__":
    main()
