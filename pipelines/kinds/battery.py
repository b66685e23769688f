"""``battery`` (``kinds=[battery]``): the graded novelty battery on a session's clean evaluation episodes.

The session's clean evaluation episodes (the episodes and dropout masks of the ``clean``
scenario's evaluation and of ``detect``) are observed again through every level of
:data:`safenav.battery.BATTERY`. For each level the job scores every step with the
summed variance (ensemble and dropout, the MPC's), the ensemble without dropout, one
member's dropout samples, and a k-nearest-neighbour distance in input space fitted on
the clean steps of other episodes: :data:`REFERENCE_FACTOR` times as many, driven by the
same agent from the seed :func:`reference_seed`. Its metrics (AUROC, AUPR, FPR95, the
mean score over clean; the calibration of P_coll against the session's training label)
go to MLflow as ``battery/<condition>/L<level index>/<detector>/<metric>``
(``battery/clean/calibration/*`` in distribution); ``battery.csv`` holds the same rows with
the levels' names. Each level of :data:`safenav.battery.SHIFTS` has its own episodes, driven by the same
agent in the shifted environment from the evaluation seed (so the two models' jobs meet the same
situations): the same detectors score their steps against the clean ones
(:func:`safenav.battery.shift_rows`). An ``on_policy`` row of each shift level, of the clean episodes and
of each corruption level (driven with that corruption: at ``share`` 1 by the evaluation's corruption wrapper, at a
smaller share by :class:`safenav.battery.PartiallyCorruptedAgent`, which corrupts that share of the agent's
observations) holds the collision, goal and timeout rates, the mean summed variance at the decisions over the clean episodes' (``ratio``) and the
spread of the variance term likewise (``spread_ratio``). ``roc.csv`` holds the ROC curves at
:data:`safenav.battery.PAPER_LEVELS` on a grid of false-positive rates, and ``reliability.csv`` the
reliability diagrams' bins.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipelines.kinds import LIBRARY, Kind
from pipelines.kinds.common import agent, clean_episodes, eval_seed, trained_ensemble

#: Reference (kNN fit) episodes per evaluation episode.
REFERENCE_FACTOR = 2
#: The k of the kNN detector the job scores (the study's report names the one chosen on tuning seeds).
KNN_KS = (1, 5, 20)
#: The false-positive rates the ROC curves are kept at (their TPR interpolated), so seeds can be averaged.
ROC_GRID = np.linspace(0.0, 1.0, 101)


def reference_seed(job) -> int:
    """The seed of the kNN detector's reference episodes: no session's evaluation episodes (1,000,000 + seed
    + index) reach it."""
    return 2_000_000 + job.seed


#: The on-policy columns of a ``detector == "on_policy"`` row (besides ``ratio``, the mean summed variance
#: at the decisions over the clean episodes'): rates over the level's episodes.
ON_POLICY = ("collision", "goal", "timeout")


def _on_policy_row(condition: str, level: str, index: int, batch, clean) -> dict[str, Any]:
    """How the agent drove in ``batch`` (the clean episodes' row has ``condition`` clean): its outcome rates,
    and its mean summed variance at the decisions and the mean spread of its variance term over ``clean``'s
    (NaN for the unaware model, whose variance term is 0)."""
    timeout = ~(batch.collision | batch.goal)
    var, spread = batch.var_sum.mean(), batch.term_spread[:, 0].mean()
    clean_var, clean_spread = clean.var_sum.mean(), clean.term_spread[:, 0].mean()
    return {
        "condition": condition,
        "level": level,
        "level_index": index,
        "detector": "on_policy",
        "collision": float(batch.collision.mean()),
        "goal": float(batch.goal.mean()),
        "timeout": float(timeout.mean()),
        "ratio": float(var / clean_var) if clean_var > 0 else float("nan"),
        "spread_ratio": float(spread / clean_spread) if clean_spread > 0 else float("nan"),
    }


def _ga3c_weights() -> str | None:
    """The converted GA3C-CADRL weights' SHA-256 (their sidecar file), "present" without one, None if missing."""
    from safenav.env.ga3c import weights_path  # deferred: the kind's library code

    path = weights_path()
    if not path.is_file():
        return None
    sidecar = path.with_name(path.name + ".sha256")
    return sidecar.read_text().split()[0] if sidecar.is_file() else "present"


def shift_available(shift) -> bool:
    """False for the GA3C-CADRL behaviour when its converted weights are missing (``make ga3c`` converts them;
    ``make reproduce`` does so first), which the job then leaves out and counts in ``battery/shifts_skipped``."""
    if dict(shift.env).get("pedestrian") != "ga3c":
        return True
    from safenav.env.ga3c import weights_path  # deferred: the kind's library code

    return weights_path().is_file()


def key_inputs(cfg, job) -> dict[str, Any]:
    # The levels (safenav.battery.BATTERY) are code of the kind's library, hashed into the key with it.
    return {
        "seed": job.seed,
        "env": job.env,
        "eval_lambda_var": job.eval_lambda_var,
        "eval_episodes": job.eval_episodes,
        "layout": job.episode_options,
        "knn_ks": list(KNN_KS),
        "reference_factor": REFERENCE_FACTOR,
        "label": {"label": job.training.label, "label_horizon": job.training.label_horizon},
        # whether the GA3C-CADRL behaviour shift can run (shift_available): its rows exist only with the weights
        "ga3c_weights": _ga3c_weights(),
    }


def run(spec, out: Path) -> dict[str, Any]:
    # deferred: this kind's own library code, loaded when it runs (planning imports every kind)
    from safenav.battery import (
        BATTERY,
        PAPER_LEVELS,
        SHIFTS,
        PartiallyCorruptedAgent,
        calibration,
        roc_curve,
        run_battery,
        shift_rows,
    )
    from safenav.training import ExperienceSet, rollout

    job = spec.job
    ensemble = trained_ensemble(spec)
    seed = eval_seed(job)
    batch = clean_episodes(ensemble, job)
    reference = clean_episodes(ensemble, job, REFERENCE_FACTOR * job.eval_episodes, reference_seed(job))
    experience = ExperienceSet(ensemble.config)  # the training loop's own labels of these steps
    experience.add(batch)
    labels = experience.labels(job.training.label, job.training.label_horizon)
    result = run_battery(
        ensemble,
        batch.obs,
        batch.actions,
        batch.episode,
        labels,
        reference.obs,
        reference.episode,
        seed,
        knn_ks=KNN_KS,
    )
    rows = result.metrics() + [_on_policy_row("clean", "clean", -1, batch, batch)]
    for condition, levels in BATTERY.items():  # on policy: every level, driven from the evaluation seed
        for index, level in enumerate(levels):
            driver = agent(ensemble, job, job.eval_lambda_var, job.eval_episodes)
            every_step = level.share == 1.0
            driven = rollout(
                driver if every_step else PartiallyCorruptedAgent(driver, level, seed),
                job.env,
                job.eval_episodes,
                seed=seed,
                corruption=level.corruption if every_step else None,
                options=job.reset_options(),
            )
            rows.append(_on_policy_row(condition, level.name, index, driven, batch))
    skipped = []
    for condition, levels in SHIFTS.items():
        for index, shift in enumerate(levels):
            if not shift_available(shift):
                skipped.append(f"{condition}/{shift.name}")
                continue
            env = shift.apply(job.env)
            shifted = rollout(
                agent(ensemble, job, job.eval_lambda_var, job.eval_episodes),
                env,
                job.eval_episodes,
                seed=seed,
                options=job.reset_options(),
            )
            shifted_experience = ExperienceSet(ensemble.config)
            shifted_experience.add(shifted)
            shifted_labels = shifted_experience.labels(job.training.label, job.training.label_horizon)
            rows += shift_rows(
                ensemble,
                condition,
                index,
                shift,
                shifted.obs,
                shifted.actions,
                shifted.episode,
                shifted_labels,
                env.dt,
                result,
                batch.episode,
                reference.obs,
                reference.episode,
                seed,
                knn_ks=KNN_KS,
            )
            rows.append(_on_policy_row(condition, shift.name, index, shifted, batch))
    metrics = {
        "battery/steps": float(len(batch.episode)),
        "battery/reference_steps": float(len(reference.episode)),
        "battery/label_rate": float(labels.mean()),
        "battery/var_clean": float(result.clean.var.mean()),
    }
    for row in rows:
        where = "clean" if row["level"] == "clean" else f"{row['condition']}/L{row['level_index']}"
        for name in ("auroc", "aupr", "fpr95", "ratio", "ece", "brier", "nll", *ON_POLICY, "spread_ratio"):
            value = row.get(name)
            if value is not None and not (isinstance(value, float) and math.isnan(value)):
                metrics[f"battery/{where}/{row['detector']}/{name}"] = float(value)
    metrics["battery/shifts_skipped"] = float(len(skipped))
    pd.DataFrame(rows).to_csv(out / "battery.csv", index=False)

    curves = []
    for condition, level in PAPER_LEVELS.items():
        for detector in result.detectors():
            fpr, tpr = roc_curve(*result.detector_scores((condition, level), detector))
            # The curve's upper envelope at each grid FPR (a vertical step keeps its highest TPR).
            on_grid = np.interp(ROC_GRID, fpr, tpr)
            on_grid = np.maximum(on_grid, [tpr[fpr <= x].max() for x in ROC_GRID])
            curves += [
                {"condition": condition, "level": level, "detector": detector, "fpr": x, "tpr": y}
                for x, y in zip(ROC_GRID, on_grid, strict=True)
            ]
    pd.DataFrame(curves).to_csv(out / "roc.csv", index=False)

    bins = []
    probes = {("clean", "clean"): result.clean.prob_taken}
    probes.update({key: result.novel[key].prob_taken for key in PAPER_LEVELS.items()})
    for (condition, level), prob in probes.items():
        cal = calibration(prob, labels)
        bins += [
            {"condition": condition, "level": level, "bin": b, "mean_prob": m, "frequency": f, "count": int(c)}
            for b, (m, f, c) in enumerate(zip(cal.bin_mean_prob, cal.bin_frequency, cal.bin_count, strict=True))
        ]
    pd.DataFrame(bins).to_csv(out / "reliability.csv", index=False)
    return {"metrics": metrics}


KIND = Kind(
    "battery",
    "navigation",
    run,
    key_inputs,
    library=(*LIBRARY, "detection", "battery"),
    upstream=("session",),
    wanted=lambda cfg, job: False,  # planned only when a sweep's kinds=[battery] asks for it
    per_session=True,
)
