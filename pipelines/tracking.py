"""MLflow bookkeeping, done by the parent process only.

Workers return results; the parent logs them with ``MlflowClient`` (one batch per
run). Runs are found again by their ``config_hash`` tag, which is the job's cache
key: a job whose run exists is not logged twice, so re-running a finished sweep
creates no runs, and a sweep restarted after a crash logs only what is missing.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from pipelines.config import ROOT

PARAM_LIMIT = 500  # MLflow's length limit for a param value


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def flatten(config: Any, prefix: str = "") -> dict[str, str]:
    """Nested dict -> ``{"a.b.c": "value"}`` strings, as MLflow params."""
    if isinstance(config, dict):
        out: dict[str, str] = {}
        for k, v in config.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): str(config)[:PARAM_LIMIT]}


class Tracker:
    """One MLflow experiment (a study) in a tracking store."""

    def __init__(self, uri: str, experiment: str, artifact_root: str | None = None) -> None:
        import mlflow
        from mlflow.tracking import MlflowClient

        mlflow.set_tracking_uri(uri)
        self.client = MlflowClient(tracking_uri=uri)
        found = self.client.get_experiment_by_name(experiment)
        if found is None:
            location = None if artifact_root is None else Path(artifact_root, experiment).as_uri()
            self.experiment_id = self.client.create_experiment(experiment, artifact_location=location)
        else:
            self.experiment_id = found.experiment_id
        self.commit = git_commit()

    def find(self, config_hash: str) -> str | None:
        runs = self.client.search_runs([self.experiment_id], filter_string=f"tags.config_hash = '{config_hash}'",
                                       max_results=1)  # fmt: skip
        return runs[0].info.run_id if runs else None

    def parent_run(self, sweep_hash: str, name: str, params: dict[str, str]) -> str:
        """The sweep's parent run: found by its hash, or created."""
        existing = self.find(sweep_hash)
        if existing is not None:
            return existing
        run = self.client.create_run(self.experiment_id, run_name=name,
                                     tags={"config_hash": sweep_hash, "kind": "sweep", "git_commit": self.commit})  # fmt: skip
        from mlflow.entities import Param

        self.client.log_batch(run.info.run_id, params=[Param(k, v) for k, v in params.items()])
        self.client.set_terminated(run.info.run_id)
        return run.info.run_id

    def log_job(self, result: dict[str, Any], job_dir: Path, parent_id: str | None, tags: dict[str, str]) -> str:
        """One child run for a job result, unless a run with its hash exists; return the run id."""
        existing = self.find(result["key"])
        if existing is not None:
            return existing
        from mlflow.entities import Metric, Param

        all_tags = {"config_hash": result["key"], "kind": result["kind"], "git_commit": self.commit,
                    "code_version": result["code_version"], "upstream": ",".join(result["upstream"]), **tags}  # fmt: skip
        if parent_id is not None:
            all_tags["mlflow.parentRunId"] = parent_id
        run = self.client.create_run(self.experiment_id, run_name=result["label"], tags=all_tags)
        run_id = run.info.run_id
        params = flatten(result.get("resolved") or result["config"])
        metrics = [Metric(k, float(v), 0, 0) for k, v in result.get("metrics", {}).items()]
        for name, values in result.get("series", {}).items():
            metrics += [Metric(name, float(v), 0, step) for step, v in enumerate(values)]
        param_list = [Param(k, v) for k, v in params.items()]
        for start in range(0, len(param_list), 100):  # MLflow's batch limits: 100 params, 1000 metrics
            self.client.log_batch(run_id, params=param_list[start : start + 100])
        for start in range(0, len(metrics), 1000):
            self.client.log_batch(run_id, metrics=metrics[start : start + 1000])
        import yaml

        self.client.log_text(run_id, yaml.safe_dump(result.get("resolved") or result["config"], sort_keys=False),
                             "config.yaml")  # fmt: skip
        self.client.log_text(run_id, json.dumps(result["config"], indent=2), "keyed_config.json")
        for path in sorted(job_dir.rglob("*")):
            if path.is_file() and path.name != "result.json":
                parent = path.parent.relative_to(job_dir)
                self.client.log_artifact(run_id, str(path), None if str(parent) == "." else str(parent))
        self.client.set_terminated(run_id)
        return run_id

    def child_runs(self, parent_id: str) -> list:
        return self.client.search_runs([self.experiment_id], filter_string=f"tags.mlflow.parentRunId = '{parent_id}'",
                                       max_results=10_000)  # fmt: skip
