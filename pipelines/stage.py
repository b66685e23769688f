"""Running one stage on its own: ``python -m pipelines.<stage> key=value ...``.

The stage composes the same config as the sweep, runs the stages it reads first
(from the cache when they have run), and logs one MLflow run per job.
"""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import OmegaConf

from pipelines.config import (
    ConfigError,
    build_job,
    check_output_locations,
    check_writable,
    compose_config,
    lock_timeout,
    tracking_dir,
)
from pipelines.jobs import collect_spec, evaluate_spec, execute_reporting, resample_spec, train_spec

EXIT_BAD_INPUT = 2


def _specs(kind: str, overrides: list[str]):
    cfg = compose_config(overrides)
    if kind == "evaluate" and ("scenario" not in cfg or cfg.scenario is None):
        raise ConfigError("evaluate needs a scenario: add scenario=<name> (train, noise, dropped, mask_vel, mask_pos)")
    job = build_job(cfg)
    cache = Path(str(cfg.paths.cache))
    resolved = OmegaConf.to_container(cfg)
    if kind in ("train", "evaluate"):
        train = train_spec(job, cache, progress=bool(cfg.progress), resolved=resolved)
        specs = [train] if kind == "train" else [train, evaluate_spec(job, cache, train, resolved=resolved)]
    elif kind in ("collect", "resample"):
        collect = collect_spec(job, cache, resolved=resolved)
        specs = [collect] if kind == "collect" else [collect, resample_spec(job, cache, collect, resolved=resolved)]
    else:
        raise ValueError(f"unknown stage {kind!r}")
    check_output_locations(cfg)  # all of them before check_writable creates a folder
    from pipelines.tracking import check_store

    check_store(str(cfg.tracking.uri), lock_timeout(cfg))  # an existing store, or a server: creates nothing
    check_writable(cache, "cache")
    folder = tracking_dir(str(cfg.tracking.uri))
    if folder is not None:
        check_writable(folder, "tracking")
    return cfg, specs


def main(kind: str, argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(f"usage: python -m pipelines.{kind} [KEY=VALUE ...]\n\nThe same keys as the sweep: "
              "python -m pipelines.sweep --help lists the groups and keys.")  # fmt: skip
        return 0
    from pipelines.progress import check_override_syntax

    flags = check_override_syntax(args, f"python -m pipelines.{kind}")
    if flags is not None:
        print(f"error: {flags}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        cfg, specs = _specs(kind, args)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from pipelines.tracking import Tracker

    artifact_root = None if cfg.tracking.artifact_root is None else str(cfg.tracking.artifact_root)
    tracker = Tracker(str(cfg.tracking.uri), str(cfg.tracking.experiment), artifact_root,
                      lock_dir=Path(str(cfg.paths.cache)))  # fmt: skip
    for spec in specs:
        result = execute_reporting(spec)
        tags = {"model": spec.job.model, "seed": str(spec.job.seed)}
        if spec.kind == "evaluate":
            tags["scenario"] = str(spec.job.scenario)
        if result.get("failed"):
            run_id = tracker.log_failure(result, None, tags)
            print(f"error: {spec.label} failed: {result['error']} (logged as FAILED MLflow run {run_id}; "
                  "nothing was cached)", file=sys.stderr)  # fmt: skip
            return 1
        run_id = tracker.log_job(result, spec.path, None, tags)
        state = "from the cache" if result["cached"] else "computed"
        metrics = ", ".join(f"{k}={v:.4g}" for k, v in result.get("metrics", {}).items())
        print(f"{spec.label}: {state}; {spec.path}; MLflow run {run_id}\n  {metrics}")
    return 0
