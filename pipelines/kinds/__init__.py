"""The job kinds: one module of this package per kind, each defining ``KIND``, a :class:`Kind`.

A kind is everything the sweep needs to plan, cache, run and log one sort of job:
which task's combinations it belongs to and when a combination wants it
(:attr:`Kind.wanted`), what its cache key hashes (:attr:`Kind.key_inputs`, plus the keys of
its :attr:`Kind.upstream` jobs and its code), its runner, the library modules the
runner's output depends on (:attr:`Kind.library`, hashed into the key) and its MLflow
tags. Adding a kind is adding a module here; the registry finds it by its ``KIND``.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import json
import pkgutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from functools import cache
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from pipelines.planning.config import ROOT, ConfigError, JobConfig
from pipelines.planning.estimators import SWEEP_ESTIMATORS

#: The library modules every kind runs (its configuration, environment, agent and training loop).
LIBRARY = (
    "__init__",
    "_config",
    "training",
    "env/__init__",
    "env/environment",
    "env/ga3c",
    "env/novelty",
    "env/orca",
    "env/pedestrians",
    "env/primitives",
    "env/sim",
    "env/state",
    "agent/__init__",
    "agent/_lstm_kernel",
    "agent/_lstm_train",
    "agent/baselines",
    "agent/ensemble",
    "agent/estimator",
    "agent/mpc",
    "agent/policy",
    *(f"agent/estimators/{name}" for name in SWEEP_ESTIMATORS),
)
#: The module of this package that holds the code several kinds' runners share (hashed into each key).
COMMON = "common"


def _always(cfg, job) -> bool:
    return True


def _no_tags(spec) -> dict[str, str]:
    return {}


@dataclass(frozen=True)
class Kind:
    """One kind of job (see the module docstring)."""

    name: str
    #: the task of the sweep combinations it belongs to (``navigation`` or ``novelty_1d``)
    task: str
    #: ``(spec, output folder) -> {"metrics": ..., "series": ...}``, writing its files into the folder
    run: Callable[[Any, Path], dict[str, Any]]
    #: ``(composed config, JobConfig) -> the configuration the key hashes`` (only what the output depends on)
    key_inputs: Callable[[Any, Any], dict[str, Any]]
    #: library modules (paths under safenav/, without .py) whose code decides the output
    library: tuple[str, ...] = LIBRARY
    #: kinds whose output it reads, planned for the same combination
    upstream: tuple[str, ...] = ()
    #: ``(composed config, JobConfig) -> bool``: whether a combination of its task plans it (a sweep also plans
    #: every kind its ``kinds=[...]`` names)
    wanted: Callable[[Any, Any], bool] = _always
    #: one job per training session (its logged config names no scenario), not one per scenario
    per_session: bool = False
    #: MLflow tags of its runs beyond the session's (model, seed, ...)
    tags: Callable[[Any], dict[str, str]] = _no_tags
    #: whether the job draws a progress bar of its own (the sweep's ``progress`` setting)
    progress: bool = False
    #: the keys of the composed config logged with its runs (None: all)
    logged: tuple[str, ...] | None = None
    #: ``(logged config) -> logged config``: the values the job runs with where they differ from the config's
    #: (a copy to change; e.g. an evaluation that runs with lambda_v = 0 logs 0)
    logged_as: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    #: called with the spec once the job's cache entry is in place (e.g. to drop what it kept to resume)
    on_done: Callable[[Any], None] | None = None
    module: str = field(default="", compare=False)


@cache
def registry() -> dict[str, Kind]:
    """Every kind of this package, by name, in the order they run (upstream kinds first)."""
    found: dict[str, Kind] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name == COMMON:
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        kind = getattr(module, "KIND", None)
        if not isinstance(kind, Kind):
            raise TypeError(f"{module.__name__} defines no KIND (a pipelines.kinds.Kind)")
        if kind.name in found:
            raise ValueError(f"two modules define the job kind {kind.name!r}")
        object.__setattr__(kind, "module", info.name)
        found[kind.name] = kind
    for kind in found.values():
        unknown = [u for u in kind.upstream if u not in found]
        if unknown:
            raise ValueError(f"kind {kind.name!r} reads unknown kind(s) {unknown}; valid: {sorted(found)}")
    ordered: dict[str, Kind] = {}
    while len(ordered) < len(found):  # upstream kinds first; among those ready, the ones every sweep plans
        ready = sorted(
            (k for k in found.values() if k.name not in ordered and set(k.upstream) <= set(ordered)),
            key=lambda k: (k.wanted is not _always, k.name),
        )
        if not ready:
            raise ValueError(f"the kinds {sorted(set(found) - set(ordered))} read each other in a circle")
        ordered.update((k.name, k) for k in ready)
    return ordered


def get(name: str) -> Kind:
    kinds = registry()
    if name not in kinds:
        raise ValueError(f"unknown job kind {name!r}; valid: {sorted(kinds)}")
    return kinds[name]


def code_files(name: str) -> list[str]:
    """The files (relative to the checkout) whose code decides the output of a job of kind ``name``."""
    kind = get(name)
    return [
        f"pipelines/kinds/{kind.module}.py",
        f"pipelines/kinds/{COMMON}.py",
        *(f"safenav/{m}.py" for m in sorted(set(kind.library))),
    ]


def depth(name: str) -> int:
    """0 for a kind that reads no other job, else one more than the deepest kind it reads."""
    kind = get(name)
    return 0 if not kind.upstream else 1 + max(depth(u) for u in kind.upstream)


def session_tags(spec) -> dict[str, str]:
    """The tags every navigation job of a training session has (model, seed, layout, pedestrian, lambda_v, setting)."""
    train = spec.job.training
    return {
        "model": spec.job.model,
        "seed": str(spec.job.seed),
        "layout": spec.job.layout,
        "pedestrian": spec.job.env.pedestrian,
        "lambda_var_start": f"{train.lambda_var_start:g}",
        "lambda_var_end": f"{train.lambda_var_end:g}",
        "setting": str(spec.resolved.get("setting_name", "default")),
    }


def tags(spec, budget: str = "unknown") -> dict[str, str]:
    """A job's MLflow tags: its session's (navigation), its kind's own, and the budget it ran at."""
    budget = str((spec.resolved.get("budget") or {}).get("name", budget))
    kind = get(spec.kind)
    base = session_tags(spec) if kind.task == "navigation" else {"task": kind.task, "seed": str(spec.job.seed)}
    return {**base, **kind.tags(spec), "budget": budget, RUN_NAME: run_name(spec)}


def label(spec) -> str:
    """A job's one-line name: its kind, model, seed and what sets it apart."""
    j = spec.job
    kind = get(spec.kind)
    if kind.task != "navigation":
        return f"{spec.kind} seed={j.seed}"
    parts = [spec.kind, j.model, f"seed={j.seed}"]
    if j.layout != "random":
        parts.append(f"layout={j.layout}")
    start, end = j.training.lambda_var_start, j.training.lambda_var_end
    parts.append(f"lambda_v={start:g}->{end:g}" if start != end else f"lambda_v={end:g}")
    if not kind.per_session:
        parts.append(f"scenario={j.scenario}")
    cell = spec.resolved.get("setting_name", "default")
    if cell != "default":
        parts.append(f"setting={cell}")
    return " ".join(parts)


#: MLflow's tag of a run's name (the name its UI shows): :func:`tags` sets it to :func:`run_name`.
RUN_NAME = "mlflow.runName"
#: How a run name says a scenario (a behaviour shift says its pedestrian).
SCENARIO_WORDS = {
    "clean": "clean observations",
    "noise": "added noise",
    "dropped": "dropped observations",
    "mask_vel": "masked velocity",
    "mask_pos": "masked position",
}
#: What a run of these kinds is, in its name (an evaluation says only its scenario).
KIND_WORDS = {
    "session": "training session",
    "detect": "fixed-state detection",
    "evaluate_untrained": "untrained",
    "evaluate_without_variance": "without variance",
    "novelty_1d": "1-D novelty",
}


def run_name(spec) -> str:
    """A job's MLflow run name, read as a sentence: ``aware · seed 3 · masked position``, then what else sets the
    job apart (its kind unless an evaluation, a layout, a lambda_v schedule, a setting).

    :func:`label` stays the job's one-line name in logs and progress bars."""
    j = spec.job
    kind = get(spec.kind)
    if kind.task != "navigation":
        return f"{KIND_WORDS.get(spec.kind, spec.kind)} · seed {j.seed}"
    parts = [str(j.model), f"seed {j.seed}"]
    if not kind.per_session:
        scenario = str(j.scenario)
        pedestrian = scenario.removeprefix("behaviour_")
        parts.append(SCENARIO_WORDS.get(scenario, f"{pedestrian} pedestrian" if pedestrian != scenario else scenario))
    if spec.kind in KIND_WORDS:
        parts.append(KIND_WORDS[spec.kind])
    if j.layout != "random":
        parts.append(f"{j.layout} layout")
    start, end = j.training.lambda_var_start, j.training.lambda_var_end
    if start != 0 or end != 0:  # lambda_v = 0 is what makes a model unaware: its name says so
        parts.append(f"lambda_v {start:g}→{end:g}" if start != end else f"lambda_v {end:g}")
    cell = spec.resolved.get("setting_name", "default")
    if cell != "default":
        parts.append(f"setting {cell}")
    return " · ".join(parts)


#: The top-level true/false switches of the primary config that decide what a sweep plans and keeps.
SWITCHES = ("detection", "learning", "keep_cycles")


def check_switches(cfg) -> None:
    """ConfigError unless every switch of :data:`SWITCHES` is true or false (before any job is planned)."""
    for key in SWITCHES:
        flag(cfg, key)


def flag(cfg, key: str) -> bool:
    """The boolean config key ``key`` (False when absent); ConfigError unless true or false."""

    value = cfg.get(key, False)
    if not isinstance(value, bool):
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    return value


def requested(cfg) -> list[str]:
    """The kinds the config's ``kinds`` list names; ConfigError for a name that is no kind."""

    names = cfg.get("kinds") or []
    names = OmegaConf.to_container(names) if OmegaConf.is_config(names) else names
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"kinds must be a list of job kinds, got {names!r}; valid: {sorted(registry())}")
    unknown = [n for n in names if n not in registry()]
    if unknown:
        raise ConfigError(f"unknown job kind(s) {unknown} in kinds; valid: {sorted(registry())}")
    return names


@cache
def code_version(kind: str = "session") -> str:
    """Hash of the code that computes a job of ``kind`` (:func:`pipelines.kinds.code_files`).

    The key hashes the job's configuration as library objects, so the code that builds
    them from a Hydra config (``pipelines.planning.config``) is not part of it.
    """

    digest = hashlib.sha256()
    for name in code_files(kind):
        digest.update(name.encode())
        digest.update((ROOT / name).read_bytes())
    return digest.hexdigest()[:16]


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types, dataclasses as dicts and dict keys sorted (what a key hashes)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    if hasattr(value, "__dataclass_fields__") and not isinstance(value, type):
        # as jsonable(asdict(value)), without asdict's deep copy of every field first
        return {f.name: jsonable(getattr(value, f.name)) for f in sorted(fields(value), key=lambda f: f.name)}
    if hasattr(value, "__dataclass_fields__"):
        return jsonable(asdict(value))  # a dataclass itself, not an instance: asdict says so
    return str(value)


@dataclass(frozen=True)
class JobSpec:
    """One unit of work: its kind, the configuration it depends on, and where its output goes."""

    kind: str
    job: JobConfig
    cache_dir: Path
    upstream: tuple[str, ...] = ()
    progress: bool = False
    #: the configuration the key hashes (only what the job's output depends on)
    key_inputs: dict[str, Any] = field(default_factory=dict)
    #: the whole composed config of the job, logged with it (not part of the key)
    resolved: dict[str, Any] = field(default_factory=dict, compare=False)
    #: the code version of its kind, fixed when the job is planned, so that a worker computes the
    #: same key even if the sources change while a sweep runs
    code: str = ""

    def __post_init__(self) -> None:
        if not self.code:
            object.__setattr__(self, "code", code_version(self.kind))

    @property
    def key(self) -> str:
        payload = {
            "kind": self.kind,
            "config": jsonable(self.key_inputs),
            "upstream": list(self.upstream),
            "code": self.code,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]

    @property
    def path(self) -> Path:
        return self.cache_dir / self.kind / self.key

    @property
    def label(self) -> str:

        return label(self)


def spec(
    name: str,
    job,
    cache_dir: Path,
    cfg=None,
    upstream: dict[str, Any] | None = None,
    resolved: dict | None = None,
    progress: bool = False,
):
    """The :class:`JobSpec` of a job of kind ``name`` for ``job``; ``upstream`` maps each kind it
    reads to that job's spec (for the same combination)."""

    kind = get(name)
    upstream = upstream or {}
    missing = [u for u in kind.upstream if u not in upstream]
    if missing:
        raise ValueError(f"a {name} job reads {list(kind.upstream)}: give the spec of {missing}")
    view = dict(resolved or {})
    if kind.logged is not None:
        view = {k: v for k, v in view.items() if k in kind.logged}
    if kind.per_session:  # shared by every scenario of the session: its logged config names none
        view.pop("scenario", None)
    if kind.logged_as is not None:
        view = kind.logged_as(copy.deepcopy(view))
    return JobSpec(
        name,
        job,
        Path(cache_dir),
        tuple(upstream[u].key for u in kind.upstream),
        progress and kind.progress,
        kind.key_inputs(cfg, job),
        view,
    )
