"""The runners of the job kinds: ``(spec, output folder) -> result dict``, and the code each one runs.

A job's cache key hashes the code its kind runs (:data:`KIND_CODE`: this module and
the library modules the runner imports, checked by a test against what it really
imports), so an edit elsewhere (the cache, the sweep, a figure, another kind's
library module) keeps every finished job valid.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.config import JobConfig, Novelty1DConfig
from pipelines.jobs import JobSpec, verified_bytes

_LIBRARY = ("__init__", "_config", "_lstm_kernel", "agent", "baselines", "ensemble", "envs", "estimator", "ga3c",
            "mpc", "novelty", "orca", "pedestrians", "primitives", "sim", "state", "training")  # fmt: skip
#: Library modules (under safenav/) whose code decides each kind's output, besides this module.
KIND_CODE: dict[str, tuple[str, ...]] = {
    "train": _LIBRARY,
    "evaluate": (*_LIBRARY, "render"),
    "detect": (*_LIBRARY, "detection"),
    "collect": _LIBRARY,
    "resample": _LIBRARY,
    "novelty_1d": ("__init__", "_config", "regional_1d", *_LIBRARY),
}
TRAJECTORY_PNGS = 2  # episodes drawn per evaluation


def _run_train(spec: JobSpec, out: Path) -> dict[str, Any]:
    import pandas as pd

    from safenav.ensemble import save_ensemble
    from safenav.training import train_session

    job = spec.job
    bar = None
    if spec.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=job.train.num_cycles, desc=spec.label, unit="cycle", leave=False)

    def on_cycle(cycle: int, metrics: dict[str, float]) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(collisions=f"{metrics['collision_rate']:.2f}", goals=f"{metrics['goal_rate']:.2f}")

    session = train_session(job.seed, job.env, job.ensemble, job.train, on_cycle=on_cycle,
                            episode_options=job.reset_options())  # fmt: skip
    if bar is not None:
        bar.close()
    save_ensemble(session.ensemble, out / "ensemble.pt")
    cycles = pd.DataFrame(session.cycles)
    cycles.index.name = "cycle"
    cycles.to_csv(out / "cycles.csv")
    series = {
        "train/loss": cycles["loss"].tolist(),
        "train/collision_rate": cycles["collision_rate"].tolist(),
        "train/goal_rate": cycles["goal_rate"].tolist(),
        "train/timeout_rate": cycles["timeout_rate"].tolist(),
        "train/uncertainty_sum_var": cycles["uncertainty_sum_var"].tolist(),
        "train/lambda_var": cycles["lambda_var"].tolist(),
    }
    last = session.cycles[-1]
    metrics = {"train/final_collision_rate": last["collision_rate"], "train/final_goal_rate": last["goal_rate"],
               "train/experience_steps": last["experience_steps"]}  # fmt: skip
    return {"metrics": metrics, "series": series}


def _eval_seed(job: JobConfig) -> int:
    # The same episodes for every scenario of a seed, so scenarios are compared on paired episodes.
    return 1_000_000 + job.seed


def _run_evaluate(spec: JobSpec, out: Path) -> dict[str, Any]:
    import pandas as pd
    import torch

    from safenav.agent import EnsembleAgent
    from safenav.ensemble import load_ensemble
    from safenav.mpc import CostWeights
    from safenav.training import rollout

    job = spec.job
    ensemble = load_ensemble(verified_bytes(spec.cache_dir, "train", spec.upstream[0], "ensemble.pt"))
    weights = CostWeights(job.eval_lambda_var, job.train.lambda_coll, job.train.lambda_goal)
    seed = _eval_seed(job)
    agent = EnsembleAgent(ensemble, weights, job.eval_episodes, robot_speed=job.env.robot_speed, dt=job.env.dt,
                          generator=torch.Generator().manual_seed(seed))  # fmt: skip
    batch = rollout(agent, job.evaluation_env, job.eval_episodes, seed=seed, corruption=job.corruption,
                    options=job.reset_options())  # fmt: skip
    pd.DataFrame(batch.episode_table()).to_csv(out / "episodes.csv", index=False)
    _draw_trajectories(ensemble, weights, job, seed, out)
    metrics = {f"eval/{k}": v for k, v in batch.metrics().items()}
    return {"metrics": metrics}


def _run_detect(spec: JobSpec, out: Path) -> dict[str, Any]:
    """The clean evaluation episodes (those of the ``train`` scenario), observed again through each corruption."""
    import pandas as pd
    import torch

    from safenav.agent import EnsembleAgent
    from safenav.detection import fixed_state_detection
    from safenav.ensemble import load_ensemble
    from safenav.novelty import ObservationCorruption
    from safenav.training import rollout

    job = spec.job
    ensemble = load_ensemble(verified_bytes(spec.cache_dir, "train", spec.upstream[0], "ensemble.pt"))
    seed = _eval_seed(job)
    agent = EnsembleAgent(ensemble, job.train.weights(job.eval_lambda_var), job.eval_episodes,
                          robot_speed=job.env.robot_speed, dt=job.env.dt,
                          generator=torch.Generator().manual_seed(seed))  # fmt: skip
    batch = rollout(agent, job.env, job.eval_episodes, seed=seed, options=job.reset_options())
    corruptions = {k: v if isinstance(v, ObservationCorruption) else ObservationCorruption.from_dict(v)
                   for k, v in spec.keyed["corruptions"].items()}  # fmt: skip
    results = fixed_state_detection(ensemble, batch.obs, batch.actions, batch.episode, corruptions, seed)
    steps = {"episode": batch.episode, "train": next(iter(results.values())).clean}
    metrics = {"detect/var_train": float(steps["train"].mean()), "detect/steps": float(len(batch.episode))}
    for name, result in results.items():
        steps[name] = result.novel
        metrics[f"detect/auroc_{name}"] = result.auroc
        metrics[f"detect/ratio_{name}"] = result.ratio
        metrics[f"detect/var_{name}"] = float(result.novel.mean())
    pd.DataFrame(steps).to_csv(out / "step_variances.csv", index=False)
    return {"metrics": metrics}


def _draw_trajectories(ensemble, weights, job: JobConfig, seed: int, out: Path) -> None:
    import torch

    from safenav.agent import EnsembleAgent
    from safenav.envs import PedestrianAvoidanceEnv
    from safenav.novelty import CorruptObservation
    from safenav.render import record_episode, save_episode_png

    agent = EnsembleAgent(ensemble, weights, 1, robot_speed=job.env.robot_speed, dt=job.env.dt,
                          generator=torch.Generator().manual_seed(seed))  # fmt: skip

    def policy(obs: np.ndarray, info: dict) -> int:
        if info.get("state", {}).get("time", 0) == 0:
            agent.reset()
        action, _ = agent.act(obs[None])
        agent.record(obs[None], action)
        return int(action[0])

    env = PedestrianAvoidanceEnv(**job.evaluation_env.to_kwargs())
    if job.corruption is not None and not job.corruption.is_identity:
        env = CorruptObservation(env, job.corruption)
    (out / "trajectories").mkdir()
    for k in range(TRAJECTORY_PNGS):
        record = record_episode(env, policy, seed=seed + k, options=job.reset_options())
        title = f"{job.model}, seed {job.seed}, {job.scenario}: episode {k}"
        save_episode_png(record, out / "trajectories" / f"episode_{k}.png", dpi=80, title=title)


def _run_collect(spec: JobSpec, out: Path) -> dict[str, Any]:
    import torch

    from safenav.agent import EnsembleAgent
    from safenav.ensemble import LSTMEnsemble
    from safenav.training import rollout

    job = spec.job
    ensemble = LSTMEnsemble(job.ensemble, generator=torch.Generator().manual_seed(job.seed))
    agent = EnsembleAgent(ensemble, job.train.weights(job.train.schedule(0)), job.train.episodes_per_cycle,
                          generator=torch.Generator().manual_seed(job.seed))  # fmt: skip
    batch = rollout(agent, job.env, job.train.episodes_per_cycle, seed=job.seed)
    np.savez_compressed(out / "episodes.npz", **{k: v for k, v in vars(batch).items() if isinstance(v, np.ndarray)})
    return {"metrics": {f"collect/{k}": v for k, v in batch.metrics().items()}}


def _run_resample(spec: JobSpec, out: Path) -> dict[str, Any]:
    from safenav.ensemble import bootstrap_indices

    job = spec.job
    data = np.load(io.BytesIO(verified_bytes(spec.cache_dir, "collect", spec.upstream[0], "episodes.npz")))
    steps = len(data["actions"])
    indices = bootstrap_indices(steps, job.ensemble.num_members, np.random.default_rng(job.seed))
    np.save(out / "bootstrap_indices.npy", indices)
    distinct = float(np.mean([len(np.unique(row)) / steps for row in indices]))
    return {"metrics": {"resample/steps": float(steps), "resample/distinct_fraction": distinct}}


#: Test sets of the 1-D study: pairs per side, and the obstacle bearings of its figure's curves (degrees).
NOVELTY_TEST_PAIRS = 4000
NOVELTY_CURVE_BEARINGS = {"train": 30.0, "novel": -30.0}


def _run_novelty_1d(spec: JobSpec, out: Path) -> dict[str, Any]:
    """Train the 1-D MLP ensemble on right-side obstacles; score both sides; save the figure's curves."""
    import torch

    from safenav.regional_1d import Geometry, collision_label, make_dataset, train_mlp_ensemble

    study = Novelty1DConfig(**spec.keyed)
    geometry = Geometry()
    x, y = make_dataset(study.samples, np.random.default_rng(study.seed), "right", geometry)
    model = train_mlp_ensemble(x, y, seed=study.seed, steps=study.steps)
    metrics: dict[str, float] = {}
    for name, side in (("train", "right"), ("novel", "left")):
        xs, ys = make_dataset(NOVELTY_TEST_PAIRS, np.random.default_rng(10_000 + study.seed), side, geometry)
        mean, var = model.mean_and_variance(xs, study.dropout_samples, torch.Generator().manual_seed(study.seed))
        hit = ys > 0.5
        metrics[f"novelty_1d/{name}_accuracy"] = float(((mean > 0.5) == hit).mean())
        metrics[f"novelty_1d/{name}_mean_variance"] = float(var.mean())
        metrics[f"novelty_1d/{name}_mean_variance_colliding"] = float(var[hit].mean()) if hit.any() else float("nan")
        metrics[f"novelty_1d/{name}_mean_variance_free"] = float(var[~hit].mean()) if (~hit).any() else float("nan")
    heading = np.linspace(-geometry.max_angle, geometry.max_angle, 361).astype(np.float32)
    curves: dict[str, np.ndarray] = {"heading_rad": heading}
    for name, bearing_deg in NOVELTY_CURVE_BEARINGS.items():
        bearing = np.full_like(heading, np.radians(bearing_deg))
        mean, var = model.mean_and_variance(np.stack([heading, bearing], 1), study.dropout_samples,
                                            torch.Generator().manual_seed(1 + study.seed))  # fmt: skip
        curves[f"{name}_bearing_deg"] = np.array(bearing_deg)
        curves[f"{name}_mean"], curves[f"{name}_var"] = mean, var
        curves[f"{name}_label"] = collision_label(heading, bearing, geometry).astype(np.float32)
    np.savez(out / "curves.npz", **curves)
    return {"metrics": metrics}


RUNNERS = {"train": _run_train, "evaluate": _run_evaluate, "detect": _run_detect, "collect": _run_collect,
            "resample": _run_resample, "novelty_1d": _run_novelty_1d}  # fmt: skip
