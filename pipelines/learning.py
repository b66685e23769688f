"""Does a training session learn? Each trained agent of a study against an untrained one, episode by episode.

For every evaluation job of a study's plan in ``scenarios`` (clean and noisy
observations by default), an untrained ensemble (``nn.LSTM``'s initialisation,
seeded from the session seed) is evaluated exactly as the job evaluates the
trained one: the same cost weights (lambda_v of the model at evaluation), the
same dropout seed and the same episodes. So every episode is run twice, once by
each agent, and the two are compared pairwise: McNemar's exact test on the
episodes where only one of the two collided (or reached the goal).

For a model with a variance penalty (lambda_v != 0 at evaluation) the trained
ensemble is also evaluated with lambda_v = 0 on the same episodes
(``without_variance``): it separates what the collision model has learnt from
what the variance term makes of it.

Each such evaluation is a child run (tag ``kind`` = ``evaluate_untrained`` or
``evaluate_without_variance``, ``agent``, and ``trained_run`` = the trained
evaluation's run id) of the study's parent run, with its ``episodes.csv``; a
finished one is found by its key and not run again. Everything summarised is read
back from the MLflow runs' ``episodes.csv``.

``summarise`` gives one row per (model, scenario): episodes, the two agents'
collision, goal and timeout rates and mean per-step variance sum, and the two
p-values; ``verdicts`` applies the issue's criterion (the trained agent collides
clearly less, p < 0.01, and reaches the goal in most episodes).
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import math
import tempfile
from pathlib import Path
from typing import Any

from pipelines import sweep
from pipelines.jobs import JobSpec, _jsonable
from pipelines.runners import _eval_seed

__all__ = ["COUNTERPARTS", "SCENARIOS", "counterpart_key", "evaluate_counterpart", "load_episodes", "run",
           "summarise", "verdicts", "write"]  # fmt: skip

#: Counterparts of a trained evaluation, and the MLflow run kind of each: ``untrained`` (a fresh
#: ensemble, the job's lambda_v) for every model; ``without_variance`` (the trained ensemble with
#: lambda_v = 0) for models that use a variance penalty, to tell its part from the model's.
COUNTERPARTS = {"untrained": "evaluate_untrained", "without_variance": "evaluate_without_variance"}
SCENARIOS = ("train", "noise")
#: "clearly less": McNemar's exact test on the paired episodes below this p-value
ALPHA = 0.01


def counterpart_key(spec: JobSpec, agent: str) -> str:
    """A counterpart's key: the trained evaluation's key (job config and code), the agent and the code that runs it."""
    if agent not in COUNTERPARTS:
        raise ValueError(f"unknown counterpart {agent!r}; valid: {list(COUNTERPARTS)}")
    payload = {"kind": COUNTERPARTS[agent], "evaluate": spec.key, "driver": _evaluator_version()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def _agents(spec: JobSpec) -> tuple[str, ...]:
    return ("untrained", "without_variance") if spec.job.eval_lambda_var != 0 else ("untrained",)


def evaluate_counterpart(spec: JobSpec, agent: str) -> dict[str, Any]:
    """Evaluate ``agent`` on the episodes of evaluation job ``spec``: its metrics and episode table."""
    import torch

    from pipelines.jobs import verified_bytes
    from safenav.agent import EnsembleAgent
    from safenav.ensemble import LSTMEnsemble, load_ensemble
    from safenav.mpc import CostWeights
    from safenav.training import rollout

    torch.set_num_threads(1)
    job = spec.job
    if agent == "untrained":
        ensemble = LSTMEnsemble(job.ensemble, generator=torch.Generator().manual_seed(job.seed))
        lambda_var = job.eval_lambda_var
    elif agent == "without_variance":
        ensemble = load_ensemble(verified_bytes(spec.cache_dir, "train", spec.upstream[0], "ensemble.pt"))
        lambda_var = 0.0
    else:
        raise ValueError(f"unknown counterpart {agent!r}; valid: {list(COUNTERPARTS)}")
    weights = CostWeights(lambda_var, job.train.lambda_coll, job.train.lambda_goal)
    seed = _eval_seed(job)  # the trained evaluation's episodes and dropout seed
    policy = EnsembleAgent(ensemble, weights, job.eval_episodes, robot_speed=job.env.robot_speed, dt=job.env.dt,
                           generator=torch.Generator().manual_seed(seed))  # fmt: skip
    batch = rollout(policy, job.evaluation_env, job.eval_episodes, seed=seed, corruption=job.corruption,
                    options=job.reset_options())  # fmt: skip
    return {"metrics": {f"eval/{k}": v for k, v in batch.metrics().items()}, "episodes": batch.episode_table()}


@functools.cache
def _evaluator_version() -> str:
    """Hash of :func:`evaluate_counterpart`'s source: editing the summary or the report reruns nothing."""
    return hashlib.sha256(inspect.getsource(evaluate_counterpart).encode()).hexdigest()[:16]


def _specs(plan: sweep.Plan, scenarios: tuple[str, ...]) -> list[JobSpec]:
    known = {spec.job.scenario for spec in plan.evaluations}
    unknown = [s for s in scenarios if s not in known]
    if unknown:
        raise ValueError(f"scenario(s) {unknown} are not evaluated by this study; valid: {sorted(known)}")
    return [spec for spec in plan.evaluations if spec.job.scenario in scenarios]


def run(plan: sweep.Plan, parent_run_id: str, scenarios: tuple[str, ...] = SCENARIOS) -> list[str]:
    """Evaluate (or find) the counterparts of each evaluation in ``scenarios``; their run ids."""
    from joblib import Parallel, delayed

    from pipelines.aggregate import finished_runs
    from pipelines.tracking import Tracker

    s = plan.settings
    specs = _specs(plan, scenarios)
    trained = {run.data.tags["config_hash"]: run.info.run_id
               for run in finished_runs(s["tracking_uri"], s["experiment"], "evaluate", {sp.key for sp in specs})}  # fmt: skip
    missing = [sp.label for sp in specs if sp.key not in trained]
    if missing:
        raise RuntimeError(f"no FINISHED evaluation run for {missing[:3]} ({len(missing)} in all): run the study first")
    tracker = Tracker(s["tracking_uri"], s["experiment"], s["artifact_root"], lock_dir=Path(s["cache"]))
    wanted = [(sp, agent) for sp in specs for agent in _agents(sp)]
    found = _finished(
        s, {agent: {counterpart_key(sp, agent) for sp, a in wanted if a == agent} for agent in COUNTERPARTS}
    )
    todo = [(sp, agent) for sp, agent in wanted if counterpart_key(sp, agent) not in found]
    if todo:
        with sweep._backend(s["launcher"], s["n_jobs"]) as n_jobs:  # the sweep's workers (local or Dask)
            # Logged as they arrive: an interrupted run keeps what it finished.
            results = Parallel(n_jobs=n_jobs, return_as="generator")(
                delayed(evaluate_counterpart)(sp, agent) for sp, agent in todo
            )
            for (sp, agent), result in zip(todo, results, strict=True):
                found[counterpart_key(sp, agent)] = _log(tracker, sp, agent, result, parent_run_id, trained[sp.key])
    return [found[counterpart_key(sp, agent)] for sp, agent in wanted]


def _finished(settings: dict[str, Any], keys: dict[str, set[str]]) -> dict[str, str]:
    """Run id by key of the FINISHED counterpart runs among ``keys`` (per agent): one query per kind."""
    from pipelines.aggregate import finished_runs

    return {run.data.tags["config_hash"]: run.info.run_id for agent, wanted in keys.items() if wanted
            for run in finished_runs(settings["tracking_uri"], settings["experiment"], COUNTERPARTS[agent], wanted)}  # fmt: skip


def _log(tracker, sp: JobSpec, agent: str, result: dict[str, Any], parent_run_id: str, trained_run: str) -> str:
    import pandas as pd

    with tempfile.TemporaryDirectory() as folder:
        pd.DataFrame(result["episodes"]).to_csv(Path(folder) / "episodes.csv", index=False)
        which = {"agent": agent, "evaluate_key": sp.key}
        upstream = list(sp.upstream) if agent == "without_variance" else []  # the trained ensemble's job
        record = {"key": counterpart_key(sp, agent), "kind": COUNTERPARTS[agent],
                  "label": sp.label.replace("evaluate", agent, 1), "code_version": sp.code,
                  "upstream": upstream, "metrics": result["metrics"], "config": {**_jsonable(sp.keyed), **which},
                  "resolved": {**_jsonable(sp.resolved), **which} if sp.resolved else None}  # fmt: skip
        tags = {**sweep._tags(sp), "agent": agent, "trained_run": trained_run}
        return tracker.log_job(record, Path(folder), parent_run_id, tags)


def load_episodes(plan: sweep.Plan, scenarios: tuple[str, ...] = SCENARIOS):
    """Every episode of the trained evaluations and their counterparts, read from the runs' ``episodes.csv``."""
    import mlflow
    import pandas as pd

    from pipelines.aggregate import finished_runs

    s = plan.settings
    specs = _specs(plan, scenarios)
    uri, experiment = s["tracking_uri"], s["experiment"]
    runs = {r.data.tags["config_hash"]: r.info.run_id
            for r in finished_runs(uri, experiment, "evaluate", {sp.key for sp in specs})}  # fmt: skip
    runs.update(_finished(s, {agent: {counterpart_key(sp, agent) for sp in specs} for agent in COUNTERPARTS}))
    frames = []
    with tempfile.TemporaryDirectory() as folder:
        for sp in specs:
            for agent in ("trained", *_agents(sp)):
                key = sp.key if agent == "trained" else counterpart_key(sp, agent)
                if key not in runs:
                    raise RuntimeError(f"no FINISHED {agent} run for {sp.label}: run pipelines.learning.run first")
                run_id = runs[key]
                path = mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path="episodes.csv",
                                                           dst_path=str(Path(folder, run_id)), tracking_uri=uri)  # fmt: skip
                table = pd.read_csv(path)
                table.insert(0, "run_id", run_id)
                table.insert(0, "agent", agent)
                table.insert(0, "seed", sp.job.seed)
                table.insert(0, "scenario", sp.job.scenario)
                table.insert(0, "model", sp.job.model)
                frames.append(table)
    return pd.concat(frames, ignore_index=True)


def mcnemar_p(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pairs (1 when there are none)."""
    from scipy.stats import binomtest

    n = only_first + only_second
    return 1.0 if n == 0 else float(binomtest(only_first, n, 0.5).pvalue)


def _plain(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else value


def summarise(episodes) -> Any:
    """One row per (model, scenario): both agents' rates on the paired episodes and McNemar's p for each outcome."""
    import pandas as pd

    index = ["model", "scenario", "seed", "episode"]
    values = ["collision", "goal", "timeout", "uncertainty_sum_var"]
    long = episodes.set_index([*index, "agent"])[values].astype(float)
    if not long.index.is_unique:  # one row per episode and agent, or the pairing means nothing
        twice = long.index[long.index.duplicated()][0]
        raise ValueError(f"episodes must be unique per (model, scenario, seed, episode, agent); {twice} is not")
    wide = long.unstack("agent")
    for agent in ("trained", "untrained"):
        unpaired = wide[("collision", agent)].isna() if ("collision", agent) in wide else pd.Series(True, wide.index)
        if unpaired.any():
            first = unpaired[unpaired].index[0]
            raise ValueError(
                f"{int(unpaired.sum())} episodes have no {agent} counterpart, e.g. {dict(zip(index, map(_plain, first), strict=True))}"
            )
    rows = []
    for (model, scenario), group in wide.groupby(level=["model", "scenario"]):
        row: dict[str, Any] = {"model": model, "scenario": scenario, "episodes": len(group),
                               "seeds": group.index.get_level_values("seed").nunique()}  # fmt: skip
        for outcome in ("collision", "goal", "timeout", "uncertainty_sum_var"):
            for agent in ("untrained", "trained", "without_variance"):
                column = group.get((outcome, agent))
                if column is not None and column.isna().any() and not column.isna().all():
                    raise ValueError(f"{model}, {scenario}: {agent} has only some of the episodes")
                row[f"{agent}_{outcome}" + ("" if outcome == "uncertainty_sum_var" else "_rate")] = (
                    math.nan if column is None or column.isna().all() else float(column.mean())
                )
        per_session = (
            group[[("collision", "untrained"), ("collision", "trained")]].astype(float).groupby(level="seed").mean()
        )
        row["sessions_fewer_collisions"] = int((per_session.iloc[:, 1] < per_session.iloc[:, 0]).sum())
        row["sessions_more_collisions"] = int((per_session.iloc[:, 1] > per_session.iloc[:, 0]).sum())
        for outcome in ("collision", "goal"):
            a, b = group[(outcome, "untrained")].astype(bool), group[(outcome, "trained")].astype(bool)
            row[f"{outcome}_only_untrained"], row[f"{outcome}_only_trained"] = int((a & ~b).sum()), int((~a & b).sum())
            row[f"{outcome}_p"] = mcnemar_p(row[f"{outcome}_only_untrained"], row[f"{outcome}_only_trained"])
        rows.append(row)
    return pd.DataFrame(rows)


def verdicts(summary) -> list[str]:
    """The criterion, per row of :func:`summarise`: fewer collisions (p < ALPHA) and goals in most episodes."""
    lines = []
    for row in summary.itertuples():
        fewer = row.trained_collision_rate < row.untrained_collision_rate and row.collision_p < ALPHA
        most = row.trained_goal_rate > 0.5
        verdict = "PASS" if fewer and most else "FAIL"
        why = []
        if not fewer:
            why.append(f"collisions not clearly fewer (p = {row.collision_p:.2g})")
        if not most:
            why.append(f"goals in {row.trained_goal_rate:.1%} of episodes")
        lines.append(f"- **{verdict}** {row.model}, {row.scenario}: collisions {row.untrained_collision_rate:.1%} "
                     f"untrained -> {row.trained_collision_rate:.1%} trained (McNemar p = {row.collision_p:.2g}), "
                     f"goals {row.untrained_goal_rate:.1%} -> {row.trained_goal_rate:.1%}, over {row.episodes} "
                     f"paired episodes ({row.seeds} sessions)" + (f": {'; '.join(why)}" if why else ""))  # fmt: skip
    return lines


def write(episodes, out: Path, title: str) -> list[Path]:
    """``learning.csv`` (the summary) and ``learning.md`` (table and verdicts) in ``out``."""
    summary = summarise(episodes)
    out.mkdir(parents=True, exist_ok=True)
    csv, md = out / "learning.csv", out / "learning.md"
    summary.to_csv(csv, index=False)
    shown = summary[["model", "scenario", "episodes", "untrained_collision_rate", "trained_collision_rate",
                     "collision_p", "untrained_goal_rate", "trained_goal_rate", "goal_p",
                     "untrained_uncertainty_sum_var", "trained_uncertainty_sum_var",
                     "without_variance_collision_rate", "without_variance_goal_rate",
                     "sessions_fewer_collisions", "sessions_more_collisions"]]  # fmt: skip
    md.write_text(
        f"# Does training help? {title}\n\n"
        "Each trained agent against an untrained ensemble (fresh initialisation, seeded from the session seed) with\n"
        "the same cost weights, on the same episodes (the evaluation seed of each session); p-values are McNemar's\n"
        f"exact test on the paired episodes. Criterion: the trained agent collides clearly less (p < {ALPHA}) and\n"
        "reaches the goal in most episodes. `without_variance`: the trained ensemble with lambda_v = 0 on the same\n"
        "episodes (models with a variance penalty only): the collision model's own behaviour. The test takes the\n"
        "episodes as independent pairs, but they cluster within sessions: the last two columns count the sessions\n"
        "whose trained agent collided less, and more, than its untrained counterpart.\n\n"
        + shown.to_markdown(index=False, floatfmt=".4g")
        + "\n\n"
        + "\n".join(verdicts(summary))
        + "\n"
    )
    return [csv, md]
