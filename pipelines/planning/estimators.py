"""The model group's estimator: the library's estimator defaults as config nodes, and the config a model node asks for.

A composed ``model`` node holds

- ``estimator``: which estimator, a name of :func:`safenav.agent.estimator.estimator_names` (a module of
  ``safenav/agent/estimators/``) or any importable class as ``package.module:Class``;
- ``ensemble``: the settings every estimator shares (:class:`safenav.agent.estimator.EstimatorConfig`);
- ``<name>``: each named estimator's own settings (its config class's fields beyond the shared ones).

All three come from the library's dataclass defaults (``register_library_defaults`` in
:mod:`pipelines.planning.config` stores :func:`shared_defaults` and :func:`estimator_defaults`), so a new
module in ``safenav/agent/estimators/`` is an option with its settings without any edit here, e.g.
``model.estimator=lstm model.lstm.hidden_size=32``. An estimator found by its path takes its own
settings' defaults.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, fields
from typing import Any

from safenav.agent.estimator import (
    DEFAULT_ESTIMATOR,
    ESTIMATOR_PACKAGE,
    EstimatorConfig,
    estimator_names,
    estimator_spec,
    find_estimator,
)

#: The modules of ``safenav/agent/estimators/`` the sweep's job code hashes (every kind's ``library``, in
#: :mod:`pipelines.kinds`). A sweep runs only these (and estimators outside safenav, whose source goes into
#: the key): a module added there joins this list, and with it every kind's job code, when a study of the
#: sweep first runs it. Until then its own command hashes it (``deepset``: :mod:`pipelines.crowd_designs`).
SWEEP_ESTIMATORS = ("__init__", "lstm", "pairwise")
#: Shared settings the environment fixes (not configurable).
FIXED = ("obs_dim", "num_primitives")
#: The keys of the model node besides the named estimators' (no estimator may be named one of them).
MODEL_KEYS = ("name", "uncertainty_aware", "estimator", "ensemble")


def _listed(value: Any) -> Any:
    """Tuples as lists, as a composed config gives them."""
    return [_listed(v) for v in value] if isinstance(value, tuple | list) else value


def shared_defaults() -> dict[str, Any]:
    """``model.ensemble``: the defaults of the settings every estimator shares."""
    return {k: _listed(v) for k, v in asdict(EstimatorConfig()).items() if k not in FIXED}


def own_defaults(cls: type) -> dict[str, Any]:
    """The defaults of an estimator class's own settings: its config's fields beyond :class:`EstimatorConfig`'s.

    Read from the fields, not from a config built with every default: an estimator may refuse a shared
    default (one without dropout refuses keep_prob < 1), and it is refused only when chosen.
    """
    shared = {f.name for f in fields(EstimatorConfig)}
    own = [f for f in fields(cls.config_class) if f.name not in shared]
    missing = [f.name for f in own if f.default is MISSING and f.default_factory is MISSING]
    if missing:
        raise TypeError(f"{cls.config_class.__qualname__}'s setting(s) {missing} need defaults (the config's defaults)")
    return {f.name: _listed(f.default if f.default is not MISSING else f.default_factory()) for f in own}


def sweep_estimator_names() -> list[str]:
    """The named estimators the sweep runs (:data:`SWEEP_ESTIMATORS`): only these are imported and composed, so
    planning loads no estimator module that the job code does not hash."""
    return [name for name in estimator_names() if name in SWEEP_ESTIMATORS]


def estimator_defaults() -> dict[str, Any]:
    """``model.estimator`` (the library's default estimator) and ``model.<name>`` for every estimator the sweep
    runs."""
    names = sweep_estimator_names()
    taken = sorted(set(names) & set(MODEL_KEYS))
    if taken:
        raise ValueError(
            f"the estimator module(s) {taken} of safenav/agent/estimators/ are named like keys of the model "
            f"node {list(MODEL_KEYS)}; rename them"
        )
    return {"estimator": DEFAULT_ESTIMATOR, **{name: own_defaults(find_estimator(name)) for name in names}}


def _unhashed_module(spec: Any) -> str | None:
    """The module of ``safenav/agent/estimators/`` that ``spec`` names (by name or path) when the sweep's job code
    does not hash it, found without importing it; else None."""
    if not isinstance(spec, str):
        return None
    if ":" not in spec:
        known = spec in estimator_names() and spec not in SWEEP_ESTIMATORS
        return f"{ESTIMATOR_PACKAGE}.{spec}" if known else None
    module = spec.partition(":")[0]
    package, _, stem = module.rpartition(".")
    return module if package == ESTIMATOR_PACKAGE and stem not in SWEEP_ESTIMATORS else None


def _refuse_unhashed(spec: Any, module: str | None) -> None:
    if module is None:
        return
    runnable = [n for n in SWEEP_ESTIMATORS if not n.startswith("_")]
    raise ValueError(
        f"model.estimator={spec}: the sweep's job code does not hash the estimator module {module}, so "
        f"its cache could not tell its versions apart; valid: {runnable} (or a class outside safenav as "
        "package.module:Class). pipelines.planning.estimators.SWEEP_ESTIMATORS says how one joins them"
    )


def estimator_config(model: dict[str, Any]) -> EstimatorConfig:
    """The config of the estimator ``model["estimator"]`` names: the shared settings ``model["ensemble"]`` and its
    own ``model[<its name>]``.

    ValueError (or TypeError) for an unknown estimator or a bad setting, and for own settings of another named
    estimator changed from their defaults (they would be ignored).
    """
    spec = model.get("estimator")
    _refuse_unhashed(spec, _unhashed_module(spec))  # by its name, before its module is imported
    cls = find_estimator(spec)
    package, _, stem = cls.__module__.rpartition(".")
    if package == ESTIMATOR_PACKAGE and stem not in SWEEP_ESTIMATORS:  # found through another module's name
        _refuse_unhashed(spec, cls.__module__)
    name = estimator_spec(cls)
    for other in sweep_estimator_names():
        defaults = own_defaults(find_estimator(other))
        changed = {k: v for k, v in (model.get(other) or {}).items() if defaults.get(k, v) != v}
        if other != name and changed:
            raise ValueError(
                f"model.{other} sets {changed}, which model.estimator={spec} does not read; choose "
                f"model.estimator={other}, or leave model.{other} at its defaults"
            )
    return cls.config_class.from_dict({**model.get("ensemble", {}), **(model.get(name) or {})})
