"""Decisions per second of the crowd estimators at N = 5 pedestrians, 256 episodes per call, one thread.

Prints the figures and writes results/benchmarks/pairwise.json. A decision is one episode's
:meth:`safenav.agent.policy.EnsembleAgent.act`: the estimator's samples (5 members x 20 MC-dropout
passes x 11 primitives, the default estimator ``lstm`` with its defaults, history length 4), the
cost and the argmin. ``pairwise``: :class:`safenav.agent.estimators.pairwise.PairwiseEstimator` around
the default estimator at N = 5, every slot present (the env's circle crossing), so each call runs
256 x 5 one-pedestrian windows; ``deepset``: :class:`safenav.agent.estimators.deepset.DeepSetEnsemble` at
N = 5 (its defaults: the crowd study's design, torch's operations); ``flat``: the default estimator on the
whole crowd observation (32 floats); ``single``: the default estimator itself on one-pedestrian
observations, the same 256 episodes per call, for reference. The observations and full histories come
from the env (``num_pedestrians=5``, a few goal-seeking steps after reset). Also the median time of the
pairwise call's parts in wall time (``breakdown_ms_wall``: the base estimator's batched call, everything else of the
samples, the cost).

Each figure is the median over ``--repeats`` calls, interleaved (pairwise, then single) so machine
noise hits both alike, in CPU time (``time.process_time``: on a shared machine wall time also counts
the waits for a core) and wall time. Target (issue 26): >= 20,000 decisions/s at N = 5 with the default
estimator (``meets_target``: pairwise around it; ``deepset_meets_target``: the crowd study's design).

    python benchmarks/pairwise_throughput.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402, I001  (one-thread environment before torch loads)
import numpy as np  # noqa: E402
import torch  # noqa: E402

from safenav.agent.baselines import goal_seeking_action  # noqa: E402
from safenav.agent.ensemble import EnsembleConfig  # noqa: E402
from safenav.agent.estimator import default_config, build_estimator  # noqa: E402
from safenav.agent.estimators.deepset import DeepSetConfig  # noqa: E402
from safenav.agent.estimators.pairwise import PairwiseEstimator  # noqa: E402
from safenav.agent.mpc import CostWeights  # noqa: E402
from safenav.agent.policy import EnsembleAgent  # noqa: E402
from safenav.env.environment import PedestrianAvoidanceVectorEnv  # noqa: E402
from safenav.env.sim import obs_dim  # noqa: E402

BATCH = 256
NUM_PEDESTRIANS = 5
TARGET = 20_000.0


def filled_agent(estimator, num_pedestrians: int) -> tuple[EnsembleAgent, np.ndarray]:
    """An agent over ``BATCH`` env episodes with a full history, and the current observations."""
    env = PedestrianAvoidanceVectorEnv(BATCH, num_pedestrians=num_pedestrians)
    obs, _ = env.reset(seed=0)
    agent = EnsembleAgent(estimator, CostWeights(200.0), BATCH, generator=torch.Generator().manual_seed(0))
    for _ in range(estimator.config.history_length):
        actions = goal_seeking_action(obs)
        agent.record(obs, actions)
        obs, *_ = env.step(actions)
    return agent, obs


def clocked(fn) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    base = build_estimator(default_config(), generator=torch.Generator().manual_seed(0)).eval()
    pairwise = PairwiseEstimator.wrap(base, NUM_PEDESTRIANS)
    deepset = build_estimator(
        DeepSetConfig(obs_dim=obs_dim(NUM_PEDESTRIANS)), generator=torch.Generator().manual_seed(0)
    )
    flat = build_estimator(EnsembleConfig(obs_dim=obs_dim(NUM_PEDESTRIANS)), generator=torch.Generator().manual_seed(0))
    agents = {
        "pairwise": filled_agent(pairwise, NUM_PEDESTRIANS),
        "deepset": filled_agent(deepset.eval(), NUM_PEDESTRIANS),
        "flat": filled_agent(flat.eval(), NUM_PEDESTRIANS),
        "single": filled_agent(base, 1),
    }
    assert agents["pairwise"][1][:, 5::6][:, :NUM_PEDESTRIANS].all(), "every slot present"

    # The base's batched call alone, timed inside the pairwise call.
    base_seconds: list[float] = []
    inner = base.primitive_samples

    def timed_inner(*a, **k):
        start = time.perf_counter()
        out = inner(*a, **k)
        base_seconds.append(time.perf_counter() - start)
        return out

    times: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in agents}
    samples_seconds: list[float] = []
    for agent, obs in agents.values():  # warm-up: compiled kernels, allocations
        agent.act(obs)
    for _ in range(args.repeats):
        for name, (agent, obs) in agents.items():
            wall, cpu = clocked(lambda agent=agent, obs=obs: agent.act(obs))
            times[name]["wall"].append(wall)
            times[name]["cpu"].append(cpu)
        agent, obs = agents["pairwise"]
        base.primitive_samples = timed_inner
        start = time.perf_counter()
        agent._samples(obs)
        samples_seconds.append(time.perf_counter() - start)
        del base.primitive_samples
    med = {name: {clock: _common.median(v) for clock, v in t.items()} for name, t in times.items()}
    base_ms, samples_ms = _common.median(base_seconds) * 1e3, _common.median(samples_seconds) * 1e3
    figures = {
        "batch": BATCH,
        "num_pedestrians": NUM_PEDESTRIANS,
        "samples": base.config.num_members * base.config.num_dropout_samples,
        "primitives": base.config.num_primitives,
        "history_length": base.config.history_length,
        "dropout_sites": list(base.config.dropout_sites),
        "repeats": args.repeats,
        "threads": 1,
        "pairwise_decisions_per_s_cpu": BATCH / med["pairwise"]["cpu"],
        "pairwise_decisions_per_s_wall": BATCH / med["pairwise"]["wall"],
        "deepset_decisions_per_s_cpu": BATCH / med["deepset"]["cpu"],
        "deepset_decisions_per_s_wall": BATCH / med["deepset"]["wall"],
        "flat_decisions_per_s_cpu": BATCH / med["flat"]["cpu"],
        "flat_decisions_per_s_wall": BATCH / med["flat"]["wall"],
        "deepset_meets_target": BATCH / med["deepset"]["cpu"] >= TARGET,
        "single_decisions_per_s_cpu": BATCH / med["single"]["cpu"],
        "single_decisions_per_s_wall": BATCH / med["single"]["wall"],
        "pairwise_call_ms_cpu": med["pairwise"]["cpu"] * 1e3,
        "single_call_ms_cpu": med["single"]["cpu"] * 1e3,
        "breakdown_ms_wall": {
            "base_estimator": base_ms,
            "windows_and_composition": samples_ms - base_ms,
            "cost_and_argmin": med["pairwise"]["wall"] * 1e3 - samples_ms,
        },
        "target_decisions_per_s": TARGET,
        "meets_target": BATCH / med["pairwise"]["cpu"] >= TARGET,
        "machine": _common.machine(),
        "commit": _common.commit(),
        "versions": _common.versions("torch", "numpy", "numba"),
    }
    _common.publish("pairwise", figures)


if __name__ == "__main__":
    main()
