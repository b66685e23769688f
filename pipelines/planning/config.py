"""Composing and checking configuration: where Hydra overrides become library objects.

The library's dataclasses hold the paper's constants once; this module registers
their defaults in Hydra's ConfigStore under ``library/<group>/<option>``, and every
option of a group is a file ``conf/<group>/<option>.yaml`` that composes the library's
node through its defaults list and adds only what is the pipeline's own (names,
budgets, tracking, paths, variants).
Every job's configuration is composed and turned into library objects before any
job runs; a bad override raises :class:`ConfigError`, which the entry points print
as one paragraph and turn into exit code 2.
"""

from __future__ import annotations

import argparse
import contextvars
import inspect
import math
import os
import pickle
import re
import tempfile
from dataclasses import asdict, dataclass, fields, replace
from functools import cache
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pipelines.planning.estimators import estimator_config, estimator_defaults, shared_defaults
from safenav._config import is_finite_number, require_int
from safenav.agent.estimator import EstimatorConfig
from safenav.env.novelty import NOVEL_CONDITIONS, ObservationCorruption
from safenav.env.pedestrians import PEDESTRIAN_POLICIES
from safenav.env.sim import MAX_MAGNITUDE, EnvConfig, check_start, sample_episode, validate_episode_options
from safenav.training import TrainConfig

ROOT = Path(__file__).resolve().parents[2]
CONF_DIR = ROOT / "conf"
#: Groups and what each option is.
GROUPS = (
    "env",
    "pedestrian",
    "layout",
    "scenario",
    "model",
    "mpc",
    "training",
    "budget",
    "novelty_1d",
    "tracking",
    "launcher",
    "paths",
    "setting",
)
#: What a job of the sweep computes: the navigation pipeline (train, then evaluate) or the 1-D novelty study.
TASKS = ("navigation", "novelty_1d")
#: Scenario names ``behaviour_<policy>``: evaluated against that pedestrian policy, with clean observations.
BEHAVIOUR_PREFIX = "behaviour_"


def _corruption_scenarios() -> tuple[str, ...]:
    """The scenarios of observation corruptions: every ``conf/scenario/<name>.yaml`` but ``all`` and the behaviour
    shifts; the library's (:data:`safenav.env.novelty.NOVEL_CONDITIONS`) first, in its order, then the others by name."""
    files = {p.stem for p in (CONF_DIR / "scenario").glob("*.yaml")}
    others = sorted(n for n in files - set(NOVEL_CONDITIONS) if n != "all" and not n.startswith(BEHAVIOUR_PREFIX))
    return tuple(n for n in NOVEL_CONDITIONS if n in files) + tuple(others)


#: What ``+scenario=all`` runs, and Table 1's rows: adding a scenario is adding its file to conf/scenario/.
SCENARIOS = _corruption_scenarios()
_ENV_PEDESTRIAN_FIELDS = ("pedestrian", "pedestrian_kwargs")
_MPC_FIELDS = ("lambda_coll", "lambda_goal", "lambda_var_start", "lambda_var_end", "lambda_var_cycles")
_BUDGET_FIELDS = ("num_cycles", "episodes_per_cycle", "train_steps_per_cycle")
_TRAIN_FIELDS = tuple(f.name for f in fields(TrainConfig) if f.name not in _MPC_FIELDS + _BUDGET_FIELDS)
#: The only modules a ``_target_`` key may name (the pipeline never instantiates one; see check_targets).
TARGET_PREFIXES = ("safenav.", "pipelines.")


class ConfigError(ValueError):
    """A configuration that cannot run; the message names the problem and the valid choices."""


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


#: Where :func:`register_library_defaults` stores the library's defaults: ``library/<group>/<option>``, which
#: ``conf/<group>/<option>.yaml`` compose through their defaults lists. Not an option of any group.
LIBRARY_GROUP = "library"


def register_library_defaults() -> None:
    """Store the library's defaults under ``library/<group>/<option>`` (idempotent).

    These nodes hold only values read from the library's dataclasses and registries; each
    ``conf/<group>/<option>.yaml`` composes one of them and adds the pipeline's own keys.
    """
    cs = ConfigStore.instance()

    def store(group: str, name: str, node: dict[str, Any]) -> None:
        cs.store(group=f"{LIBRARY_GROUP}/{group}", name=name, node=node)

    env = {k: _plain(v) for k, v in asdict(EnvConfig()).items() if k not in _ENV_PEDESTRIAN_FIELDS}
    store("env", "default", env)
    for name, cls in PEDESTRIAN_POLICIES.items():
        params = inspect.signature(cls.__init__).parameters
        kwargs = {p.name: p.default for p in params.values() if p.name != "self" and p.default is not p.empty}
        store("pedestrian", name, {"policy": name, "kwargs": kwargs})
    for name, corruption in NOVEL_CONDITIONS.items():
        store("scenario", name, {"name": name, "corruption": asdict(corruption)})
    store("scenario", "all", {"name": "all", "expand": list(SCENARIOS)})
    # Behaviour shifts: clean observations of another pedestrian than the one trained on.
    identity = asdict(ObservationCorruption())
    for name in PEDESTRIAN_POLICIES:
        store(
            "scenario",
            f"{BEHAVIOUR_PREFIX}{name}",
            {"name": f"{BEHAVIOUR_PREFIX}{name}", "corruption": identity, "pedestrian": name},
        )
    # model.ensemble: the settings every estimator shares; model.estimator and model.<name>: which estimator, and
    # each named estimator's own settings (pipelines.planning.estimators).
    store("model", "ensemble", shared_defaults())
    store("model", "estimator", estimator_defaults())
    train = TrainConfig()
    mpc = {k: getattr(train, k) for k in _MPC_FIELDS}
    mpc["eval_lambda_var"] = train.lambda_var_end  # evaluation holds lambda_v at the schedule's end
    store("mpc", "paper", mpc)
    store("training", "default", {k: getattr(train, k) for k in _TRAIN_FIELDS})


if not OmegaConf.has_resolver("project_root"):
    OmegaConf.register_new_resolver("project_root", lambda: str(ROOT))


@cache
def scenario_corruption(name: str) -> ObservationCorruption:
    """The corruption of scenario ``name`` (one of :data:`SCENARIOS`), as its file composes it."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; valid: {list(SCENARIOS)}")
    cfg = compose_config([f"+scenario={name}"])
    return ObservationCorruption.from_dict(OmegaConf.to_container(cfg.scenario.corruption))


def group_options(group: str) -> list[str]:
    """Every option of a config group: the files conf/<group>/*.yaml."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def normalize_overrides(overrides: list[str]) -> list[str]:
    """Accept ``scenario=X`` as well as ``+scenario=X`` (scenario is not in the defaults list)."""
    return ["+" + o if o.startswith("scenario=") else o for o in overrides]


def compose_config(overrides: list[str]) -> DictConfig:
    """Compose the primary config with Hydra overrides; ConfigError on anything Hydra rejects.

    The overrides are checked first (:func:`check_overrides`: no key given twice, no group removed), and the
    composed config holds the values a job runs with (:func:`apply_model`), so that what is logged is what ran.
    """
    check_overrides(overrides)
    fast = FAST_COMPOSE.get()
    if fast is not None and (cfg := fast(overrides)) is not None:
        check_additions(overrides)
        apply_model(cfg)
        return cfg
    register_library_defaults()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=normalize_overrides(list(overrides)))
        OmegaConf.resolve(cfg)
    except Exception as err:  # noqa: BLE001 - Hydra raises several types; each becomes one message
        raise ConfigError(_explain_hydra_error(err, overrides)) from None
    finally:
        GlobalHydra.instance().clear()
    check_targets(OmegaConf.to_container(cfg))
    check_additions(overrides)
    apply_model(cfg)
    return cfg


def _override_key(text: str) -> str:
    """The key (or group) an override sets, from its text: what comes before the first '=', without the
    '+', '++' or '~' in front (a key never holds '='; a value may)."""
    return text.partition("=")[0].lstrip("+~").strip()


def check_overrides(overrides: list[str]) -> None:
    """ConfigError for an override that removes a config group or a key every job reads (``~model``,
    ``model=null``, ``~seed``); keys under the free-form nodes (:data:`FREE_FORM`) may be removed."""
    for text in normalize_overrides(list(overrides)):
        key = _override_key(text)
        value = text.partition("=")[2] if "=" in text else None
        if key.startswith(tuple(f"{node}." for node in FREE_FORM)):
            continue  # free-form keys: added and removed at will, checked by the library they feed
        group = key.partition("@")[0]
        if text.startswith("~") or (group in GROUPS and value in ("null", "~")):
            if group in GROUPS:
                valid = f"choose one of its options instead: {', '.join(group_options(group))}"
            else:
                valid = f"set another value instead, e.g. {key}=VALUE"
            raise ConfigError(f"{text!r} removes {key!r}, which every job reads; {valid}")


def repeated_keys(overrides: list[str]) -> list[str]:
    """One note per key given more than once with different values, saying which value is used (the last, as
    Hydra takes it): ``seed=1 seed=0`` runs seed 0 only. The same value twice is no conflict."""
    given: dict[str, list[str]] = {}
    for text in normalize_overrides(list(overrides)):
        if "=" in text:
            given.setdefault(_override_key(text), []).append(text.partition("=")[2])
    notes = []
    for key, values in given.items():
        if len(set(values)) > 1:
            shown = ", then ".join(f"{key}={v}" for v in values)
            notes.append(
                f"note: {key} is given {len(values)} times ({shown}): the last, {key}={values[-1]}, is used and "
                f"the others are not (to run several values, sweep them: {key}={','.join(dict.fromkeys(values))})"
            )
    return notes


def check_repeated_options(argv: list[str], parser: argparse.ArgumentParser) -> None:
    """``parser.error`` (exit 2) for an option of ``parser`` given more than once in ``argv`` (argparse would keep
    the last one silently), naming each value given; call it before ``parser.parse_args(argv)``."""
    given: dict[str, list[str]] = {}
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        name, eq, value = arg.partition("=")
        if name in parser._option_string_actions and name.startswith("--"):
            action = parser._option_string_actions[name]
            shown = value if eq else (argv[i + 1] if action.nargs != 0 and i + 1 < len(argv) else "")
            given.setdefault(action.dest, []).append(f"{name} {shown}".strip())
    for dest, uses in given.items():
        if len(uses) > 1:
            parser.error(f"{' and '.join(uses)}: --{dest.replace('_', '-')} is given {len(uses)} times; give it once")


_NOTED: set[str] = set()


def print_repeated_keys(overrides: list[str]) -> None:
    """:func:`repeated_keys` on stdout with the plan (not an error: the run goes on), each note once per process
    (a driver checks a sweep more than once)."""
    for note in repeated_keys(overrides):
        if note not in _NOTED:
            _NOTED.add(note)
            print(note, flush=True)


#: The keys of the mpc group that the uncertainty-unaware model holds at 0 (lambda_v = 0 throughout).
LAMBDA_V_KEYS = ("lambda_var_start", "lambda_var_end", "eval_lambda_var")


def apply_model(cfg: DictConfig, resolved: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write into ``cfg`` (and into its resolved container ``resolved``, if given) what its model runs with: the
    unaware baseline's lambda_v is 0 throughout, whatever the mpc group says, and the logged config says 0 too
    (after checking that the values given are numbers). Returns the mpc values it overwrote, by key."""
    model, mpc = cfg.get("model"), cfg.get("mpc")
    if model is None or mpc is None or model.get("uncertainty_aware") is not False:
        return {}
    overwritten = {}
    for key in LAMBDA_V_KEYS:
        if key in mpc:
            if not is_finite_number(mpc[key]):
                raise ConfigError(f"mpc.{key} must be a finite number, got {mpc[key]!r}")
            overwritten[key] = mpc[key]
            mpc[key] = 0.0
            if resolved is not None:
                resolved["mpc"][key] = 0.0
    return overwritten


#: Nodes whose keys are free-form and checked by the library they feed (unknown keys raise there).
FREE_FORM = ("layout.options", "pedestrian.kwargs")


def check_additions(overrides: list[str]) -> None:
    """ConfigError for ``+key=value`` (or ``++``) that adds a key nothing reads: a misspelt key, say.

    Choosing a group option (``+scenario=noise``) and keys under :data:`FREE_FORM` nodes are additions
    the pipeline reads; any other new key would be ignored silently.
    """
    added = [o for o in overrides if o.startswith("+") and not o.startswith("+scenario=")]
    if not added:
        return

    base = None
    for text, override in zip(added, OverridesParser.create().parse_overrides(added), strict=True):
        key = override.key_or_group
        if key in GROUPS or key.startswith(tuple(f"{node}." for node in FREE_FORM)):
            continue
        if override.is_force_add():  # ++key=value sets an existing key, or adds a new one
            if base is None:
                base = compose_config([o for o in overrides if not o.startswith("++")])
            if OmegaConf.select(base, key, default=_MISSING) is not _MISSING:
                continue
        parent, _, leaf = key.rpartition(".")
        keys = _keys_of(parent) if parent else sorted(str(k) for k in compose_config([]))
        where = f"'{parent}'" if parent else "the config"
        known = f"; keys that exist in {where}: {', '.join(keys)}" if keys else ""
        raise ConfigError(
            f"{text!r} adds the key {key!r}, which nothing reads (a misspelt key?){known}. "
            "Set an existing key without '+'"
        )


_MISSING = object()


def check_targets(node: Any, path: str = "") -> None:
    """ConfigError for any ``_target_`` key whose value is not a callable of this project (safenav, pipelines).

    Nothing here instantiates ``_target_``; refusing foreign ones keeps a config
    from naming, say, ``os.system`` for a later ``hydra.utils.instantiate``.
    """
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        where = f"{path}.{key}" if path else str(key)
        if key == "_target_" and not (isinstance(value, str) and value.startswith(TARGET_PREFIXES)):
            raise ConfigError(
                f"{where}={value!r} names a callable outside the project; a _target_ must start with "
                f"{' or '.join(repr(p) for p in TARGET_PREFIXES)} (or remove the key: the pipeline never "
                "instantiates _target_)"
            )
        check_targets(value, where)


def quoting_hint(override: str) -> str:
    """For an override Hydra cannot parse: how to quote its value (Hydra's grammar reads ``[ ] ( ) , : ' "`` and
    spaces as syntax, and takes only ASCII unquoted)."""
    key, _, value = override.partition("=")
    quote = '"' if "'" in value else "'"
    shell = "'" if quote == '"' else '"'
    why = (
        "a value with characters outside ASCII must be quoted"
        if not override.isascii()
        else "Hydra reads characters such as [ ] ( ) , : = and spaces in a value as its own syntax; quote the value"
    )
    return f"cannot parse {override!r}: {why}, e.g. {key}={quote}{value}{quote} (in the shell: {shell}{key}={quote}{value}{quote}{shell})"


#: The groups of the primary config's defaults list (conf/config.yaml); the others are chosen with ``+group=``.
DEFAULT_GROUPS = tuple(
    key
    for entry in yaml.safe_load((CONF_DIR / "config.yaml").read_text())["defaults"]
    if isinstance(entry, dict)
    for key in entry
)


def _explain_hydra_error(err: Exception, overrides: list[str]) -> str:
    """One paragraph for what Hydra or OmegaConf raised, chosen by the exception's class and its fields (the
    override, the missing option and its group's options, the key), never by the wording of its message."""
    text = str(err).strip().splitlines()[0].rstrip(".") if str(err).strip() else type(err).__name__
    if isinstance(err, OverrideParseException):
        return quoting_hint(str(err.override))
    if isinstance(err, MissingConfigException) and err.missing_cfg_file:
        group = str(err.missing_cfg_file).partition("/")[0]
        options = err.options if err.options is not None else group_options(group)
        return f"Could not find {err.missing_cfg_file!r}. Valid options for {group!r}: {', '.join(options)}."
    cause = err.__cause__ if isinstance(err, ConfigCompositionException) else err
    if isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None):
        return _explain_key(str(cause.full_key), text)
    if isinstance(err, ConfigCompositionException):
        explained = _explain_composition(overrides)
        if explained is not None:
            return explained
    return f"bad overrides {overrides}: {text}"


def _explain_key(full_key: str, text: str) -> str:
    """The override of a key that does not exist: the keys that do, where it was meant to go."""
    parent, _, leaf = full_key.rpartition(".")
    keys = _keys_of(parent) if parent else None
    if keys is not None:
        return (
            f"Could not override {full_key!r}: {parent!r} has no key {leaf!r}. Keys that exist in {parent!r}: "
            f"{', '.join(keys)}; add a new key with '+{parent}.{leaf}=value'."
        )
    return (
        f"Could not override {full_key!r}: the config has no such key. Keys that exist: {', '.join(GROUPS)} (groups, "
        "e.g. env.dt=0.2) and seed, study, n_jobs, progress, limits; add a new key with '+key=value'. "
        "`python -m pipelines.sweep --help` lists them all."
    )


def _explain_composition(overrides: list[str]) -> str | None:
    """A composition Hydra refused, explained from the parsed overrides: several values for a stage, a group
    outside the defaults list chosen without '+', or a key added with '+' that exists (None: none of these)."""
    parsed = OverridesParser.create().parse_overrides(normalize_overrides(list(overrides)))
    for text, override in zip(overrides, parsed, strict=True):
        key = override.key_or_group
        if override.is_sweep_override():
            return (
                f"{text!r} gives several values, but a stage (session, evaluate, aggregate, ...) takes one value per "
                f"key; the sweep takes many: python -m pipelines.sweep {text} (or run the stage once per value)"
            )
        if key in GROUPS and key not in DEFAULT_GROUPS and not override.is_add() and not override.is_force_add():
            return (
                f"{text!r} chooses an option of {key!r}, which is not in the defaults list (conf/config.yaml): add it "
                f"with '+', +{text}. Valid options for {key!r}: {', '.join(group_options(key))}."
            )
        if (
            override.is_add()
            and key not in GROUPS
            and OmegaConf.select(compose_config([]), key, default=_MISSING) is not _MISSING
        ):
            return f"{text!r} adds the key {key!r}, which exists already: set it without '+', {text.lstrip('+')}"
    return None


def _keys_of(dotted: str) -> list[str] | None:
    """The keys of the node at ``dotted`` in the default config, or None if that is no node."""
    try:
        node = OmegaConf.select(compose_config([]), dotted)
    except ConfigError:
        return None
    return sorted(str(k) for k in node) if isinstance(node, DictConfig) else None


@dataclass(frozen=True)
class JobConfig:
    """Everything one job needs, as library objects (checked when built)."""

    seed: int
    model: str
    uncertainty_aware: bool
    env: EnvConfig
    ensemble: EstimatorConfig
    training: TrainConfig
    eval_lambda_var: float
    eval_episodes: int
    scenario: str | None
    corruption: ObservationCorruption | None
    #: the layout's name and its reset options as sorted (key, values) pairs (None: random episodes)
    layout: str = "random"
    episode_options: tuple[tuple[str, tuple[float, ...]], ...] | None = None
    #: the environment of the evaluation when its scenario is a behaviour shift (None: ``env``)
    eval_env: EnvConfig | None = None

    @property
    def evaluation_env(self) -> EnvConfig:
        """The environment the evaluation runs in: ``env``, or another pedestrian's for a behaviour shift."""
        return self.env if self.eval_env is None else self.eval_env

    def reset_options(self) -> dict[str, Any] | None:
        """The layout as reset options of the environment (None: every episode drawn at random)."""
        if self.episode_options is None:
            return None
        return {k: list(v) if len(v) > 1 else v[0] for k, v in self.episode_options}


def _int(cfg: DictConfig, key: str, minimum: int, prefix: str = "", maximum: int | None = None) -> int:
    value = cfg.get(key)
    try:
        require_int(prefix + key, value, minimum)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if maximum is not None and value > maximum:
        raise ConfigError(
            f"{prefix}{key}={value} is too large: at most {maximum} (2**63 - 1; the random number "
            "generators take 64-bit seeds)"
        )
    return value


def build_job(cfg: DictConfig) -> JobConfig:
    """Turn one composed config (with at most one scenario) into library objects; ConfigError if invalid."""
    seed = _int(cfg, "seed", 0, maximum=MAX_SEED)
    budget = cfg.budget
    try:
        env = EnvConfig.from_kwargs(
            **OmegaConf.to_container(cfg.env),
            pedestrian=cfg.pedestrian.policy,
            pedestrian_kwargs=OmegaConf.to_container(cfg.pedestrian.kwargs),
        )
        ensemble = estimator_config(OmegaConf.to_container(cfg.model))
        aware = cfg.model.uncertainty_aware
        if not isinstance(aware, bool):
            raise ValueError(f"model.uncertainty_aware must be true or false, got {aware!r}")
        mpc = OmegaConf.to_container(cfg.mpc)
        eval_lambda = mpc.pop("eval_lambda_var")
        if not is_finite_number(eval_lambda):
            raise ValueError(f"mpc.eval_lambda_var must be a finite number, got {eval_lambda!r}")
        eval_lambda = float(eval_lambda)
        if not aware:  # the baseline: lambda_v = 0 throughout, everything else equal
            mpc.update(lambda_var_start=0.0, lambda_var_end=0.0)
            eval_lambda = 0.0
        budget_fields = {k: budget[k] for k in _BUDGET_FIELDS}
        train = TrainConfig(**OmegaConf.to_container(cfg.training), **mpc, **budget_fields)
        eval_episodes = budget.eval_episodes
        require_int("budget.eval_episodes", eval_episodes, 1)
        scenario = corruption = eval_env = None
        if "scenario" in cfg and cfg.scenario is not None:
            scenario = str(cfg.scenario.name)
            if "expand" in cfg.scenario:
                raise ValueError("scenario 'all' expands only in the sweep; a single stage takes one scenario")
            corruption = ObservationCorruption.from_dict(OmegaConf.to_container(cfg.scenario.corruption))
            if cfg.scenario.get("pedestrian") is not None:
                eval_env = EnvConfig.from_kwargs(
                    **{**env.to_kwargs(), "pedestrian": str(cfg.scenario.pedestrian), "pedestrian_kwargs": {}}
                )
        layout, episode_options = _layout(cfg)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from None
    job = JobConfig(
        seed=seed,
        model=str(cfg.model.name),
        uncertainty_aware=aware,
        env=env,
        ensemble=ensemble,
        training=train,
        eval_lambda_var=eval_lambda,
        eval_episodes=eval_episodes,
        scenario=scenario,
        corruption=corruption,
        layout=layout,
        episode_options=episode_options,
        eval_env=eval_env,
    )
    check_work(job, limits_of(cfg))
    check_not_degenerate(job)
    return job


def build_jobs(built: dict[bytes, JobConfig] | None = None):
    """:func:`build_job` for many combinations: ``build(cfg, resolved)`` (``resolved``: the config as a plain
    container). A combination whose resolved config equals one built before but for its top-level seed gets that
    job with its own seed, checked as :func:`build_job` checks it: the seed is read nowhere else, and most
    combinations of a study differ in their seed only. Such jobs share their parts (``env``, ``training``, ...):
    frozen dataclasses, which nothing changes after planning."""
    built = {} if built is None else built

    def build(cfg: DictConfig, resolved: dict[str, Any]) -> JobConfig:
        try:
            content = pickle.dumps({k: v for k, v in resolved.items() if k != "seed"}, pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            return build_job(cfg)
        if content not in built:
            built[content] = build_job(cfg)
            return built[content]
        return replace(built[content], seed=_int(cfg, "seed", 0, maximum=MAX_SEED))

    return build


#: The limits of :func:`check_work`: the keys of the config node ``limits`` (conf/config.yaml), each a bound on
#: one dimension of a job's work (the smallest keep_prob: a lower one blows up every activation).
LIMITS = (
    "max_episode_steps",
    "max_episodes",
    "max_train_steps",
    "max_batch_size",
    "max_parameters",
    "max_decision_samples",
    "max_history_length",
    "min_keep_prob",
)


def limits_of(cfg: DictConfig) -> dict[str, float]:
    """The config node ``limits`` as {name: bound}; ConfigError for a missing, unknown or non-positive one."""
    node = cfg.get("limits")
    values = OmegaConf.to_container(node) if isinstance(node, DictConfig) else None
    if not isinstance(values, dict) or set(values) != set(LIMITS):
        raise ConfigError(f"limits must be a node with the keys {', '.join(LIMITS)}, got {values!r}")
    for name, value in values.items():
        if name == "min_keep_prob":
            if not (is_finite_number(value) and 0 < value <= 1):
                raise ConfigError(f"limits.min_keep_prob must lie in (0, 1], got {value!r}")
        else:
            _int(node, name, 1, "limits.")
    return values


def _lstm_parameters(ensemble: EstimatorConfig) -> int:
    """The weights of an LSTM ensemble: per member, the four gates' input, recurrent and bias blocks and the head
    (0 for an estimator without an LSTM's sizes: its own config bounds it)."""
    h, d = getattr(ensemble, "hidden_size", None), getattr(ensemble, "input_size", None)
    if not (isinstance(h, int) and isinstance(d, int)):
        return 0
    return ensemble.num_members * (4 * h * (d + h) + 4 * h + h + 1)


def _farthest_goal(env: EnvConfig, options: dict[str, Any] | None) -> float:
    """The longest distance (m) from the robot's start to its goal: drawn (``env.goal_distance``), or as the layout's
    reset options fix them."""
    distance = env.goal_distance[1]
    if options and ("robot_goal" in options or "robot_position" in options):
        start = options.get("robot_position", (0.0, 0.0))
        goal = options.get("robot_goal")
        distance = math.hypot(*start) + distance if goal is None else math.dist(start, goal)
    return distance


def _episode_steps(env: EnvConfig, distance: float) -> int:
    """The time limit in steps of an episode whose goal is ``distance`` m away (as the simulator sets it)."""
    return max(1, math.ceil(env.time_limit_factor * distance / (env.robot_speed * env.dt) - 1e-9))


def check_work(job: JobConfig, limits: dict[str, float]) -> None:
    """ConfigError for a job whose work exceeds one of ``limits`` (:data:`LIMITS`), naming the setting, the limit
    and how to raise it, or whose keep_prob would make every activation non-finite in float32."""
    e, t, env = job.ensemble, job.training, job.env
    distance = _farthest_goal(env, job.reset_options())
    steps = _episode_steps(env, distance)
    work = [
        (
            "max_episode_steps",
            steps,
            f"an episode's time limit in steps, env.time_limit_factor x the farthest goal / (env.robot_speed x "
            f"env.dt) = {env.time_limit_factor:g} x {distance:g} m / ({env.robot_speed:g} m/s x {env.dt:g} s),",
        ),
        (
            "max_episodes",
            t.num_cycles * t.episodes_per_cycle,
            "the episodes a session collects, budget.num_cycles x budget.episodes_per_cycle",
        ),
        ("max_episodes", job.eval_episodes, "budget.eval_episodes"),
        (
            "max_train_steps",
            t.num_cycles * t.train_steps_per_cycle,
            "the training steps of a session, budget.num_cycles x budget.train_steps_per_cycle",
        ),
        ("max_batch_size", t.batch_size, "training.batch_size"),
        (
            "max_parameters",
            _lstm_parameters(e),
            "the ensemble's weights, from model.ensemble.num_members, hidden_size and the input size",
        ),
        (
            "max_decision_samples",
            e.num_members * e.num_dropout_samples,
            "the collision predictions of one MPC decision, model.ensemble.num_members x num_dropout_samples",
        ),
        ("max_history_length", e.history_length, "model.ensemble.history_length"),
    ]
    for name, value, what in work:
        _within(name, value, what, limits[name])
    scale = np.float32(1.0) / np.float32(e.keep_prob) if np.float32(e.keep_prob) > 0 else np.float32("inf")
    if not np.isfinite(scale):
        raise ConfigError(
            f"model.ensemble.keep_prob={e.keep_prob!r} scales the kept units by 1/keep_prob, which is infinite in "
            "float32: every activation would be inf or NaN; give keep_prob >= 0.01 (1 = no dropout)"
        )
    if e.keep_prob < limits["min_keep_prob"]:
        raise ConfigError(
            f"model.ensemble.keep_prob={e.keep_prob!r} is below limits.min_keep_prob={limits['min_keep_prob']:g}: "
            f"dropout would scale the kept units by {1 / e.keep_prob:.3g} (1/keep_prob) and saturate the LSTM; "
            f"raise it, or lower the limit with limits.min_keep_prob={e.keep_prob!r} if you mean it"
        )


def _within(name: str, value: int, what: str, limit: float) -> None:
    if value > limit:
        raise ConfigError(
            f"{what} is {value:,}, more than limits.{name}={int(limit):,} (the most work a job may ask for, checked "
            f"before anything runs); lower it, or raise the limit with limits.{name}={value} if you mean it"
        )


def check_not_degenerate(job: JobConfig) -> None:
    """ConfigError for settings under which every episode is degenerate: each starts at its goal or in a collision,
    the float32 observations of the corrupted scenario are infinite, or every MPC cost overflows."""
    for env in (job.env, job.evaluation_env):
        _check_episodes(env)
        _check_layout_start(env, job.reset_options())
    corruption = job.corruption
    if corruption is not None:
        for name in ("position_noise_std", "velocity_noise_std"):
            std = getattr(corruption, name)
            if std > MAX_MAGNITUDE:
                raise ConfigError(
                    f"scenario.corruption.{name}={std:g} is beyond the environment's largest magnitude "
                    f"{MAX_MAGNITUDE:g} (m, m/s): the float32 observations lose every digit of the pedestrian "
                    f"(beyond 3.4e38 they are infinite); give at most {MAX_MAGNITUDE:g}"
                )
    _check_costs(job)


def _check_episodes(env: EnvConfig) -> None:
    near, far = env.goal_distance
    if env.goal_tolerance >= far:
        raise ConfigError(
            f"env.goal_tolerance={env.goal_tolerance:g} m is at least every goal distance (env.goal_distance="
            f"[{near:g}, {far:g}] m): every episode would start at its goal; give a tolerance below {near:g} m"
        )
    stride = env.robot_speed * env.dt
    if all(d * (1 - env.time_limit_factor) > env.goal_tolerance + stride for d in (near, far)):
        raise ConfigError(
            f"env.time_limit_factor={env.time_limit_factor:g} ends every episode before the robot can reach its goal: "
            f"even straight at it, it drives {env.time_limit_factor:g} x the goal distance ({near:g}-{far:g} m) in "
            f"the time limit, short of the goal by more than env.goal_tolerance={env.goal_tolerance:g} m; give a "
            "factor of at least 1 (the default is 2)"
        )
    reach = env.robot_radius + env.pedestrian_radius
    if getattr(env, "num_pedestrians", 1) != 1:  # a crowd starts on a circle: its starts are drawn and looked at
        rng = np.random.default_rng(0)
        try:
            draws = [np.atleast_2d(sample_episode(rng, env)["pedestrian_position"]) for _ in range(64)]
        except ValueError as err:  # no episode can be drawn at all: every reset would raise it, inside the job
            raise ConfigError(f"no episode of this environment can be drawn: {err}") from None
        if all(np.hypot(*starts.T).min() <= reach for starts in draws):  # the robot starts at the origin
            raise ConfigError(
                f"env.robot_radius={env.robot_radius:g} m and env.pedestrian_radius={env.pedestrian_radius:g} m "
                f"reach {reach:g} m: each of 64 drawn episodes of the crowd starts with a pedestrian within it, in a "
                "collision; give smaller radii (or a longer env.goal_distance)"
            )
        return
    if env.pedestrian == "static":
        farthest = env.crossing_fraction[1] * far  # the pedestrian stands on the crossing point
    else:  # |crossing - start| of the pedestrian, at its largest over the drawn fraction, distance, jitter and angle
        ratio = env.pedestrian_speed / env.robot_speed
        gaps = (1 + k * k - 2 * k * math.cos(env.crossing_angle[1]) for k in np.multiply(env.timing_jitter, ratio))
        farthest = env.crossing_fraction[1] * far * math.sqrt(max(gaps))
    if farthest <= reach:
        raise ConfigError(
            f"env.robot_radius={env.robot_radius:g} m and env.pedestrian_radius={env.pedestrian_radius:g} m reach "
            f"{reach:g} m, beyond the farthest start of the pedestrian ({farthest:.3g} m from the robot): every "
            "episode would start in a collision; give smaller radii (or a longer env.goal_distance)"
        )


def _check_layout_start(env: EnvConfig, options: dict[str, Any] | None) -> None:
    """ConfigError if the layout's reset options start every episode in a collision or at the goal: what they fix
    decides it (a drawn robot starts at the origin with the configured radii; a drawn part is left out)."""
    if not options or getattr(env, "num_pedestrians", 1) != 1:  # a crowd's layout: checked by the env at reset
        return
    far = (10 * MAX_MAGNITUDE, 10 * MAX_MAGNITUDE)  # a part left to the draw: out of reach of either check
    episode = {
        "robot_position": (0.0, 0.0),
        "robot_radius": env.robot_radius,
        "pedestrian_radius": env.pedestrian_radius,
        "pedestrian_position": far,
        "robot_goal": far,
        **validate_episode_options(options),
    }
    try:
        check_start(episode, options, env.goal_tolerance)
    except ValueError as err:
        raise ConfigError(f"layout.options: {err} (every episode of the layout would)") from None


def _check_costs(job: JobConfig) -> None:
    """ConfigError if the MPC's cost can overflow float64: then every primitive costs inf (or NaN) and the
    argmin is action 0 whatever the model predicts."""
    t, env = job.training, job.evaluation_env
    lambda_v = max(abs(t.lambda_var_start), abs(t.lambda_var_end), abs(job.eval_lambda_var))
    # Var(P) <= 1/4 and E(P) <= 1; the straight-line time to the goal stays below the episode's time limit plus
    # the goal distance, both over the robot's speed.
    seconds = (1 + env.time_limit_factor) * _farthest_goal(env, job.reset_options()) / env.robot_speed + env.dt
    largest = lambda_v / 4 + abs(t.lambda_coll) + abs(t.lambda_goal) * seconds
    if not math.isfinite(largest) or largest > np.finfo(np.float64).max / 2:
        raise ConfigError(
            f"the MPC's cost weights (lambda_v up to {lambda_v:g}, mpc.lambda_coll={t.lambda_coll:g}, "
            f"mpc.lambda_goal={t.lambda_goal:g}) make the cost overflow float64: every primitive would cost inf "
            "and the MPC pick action 0 whatever the model predicts; give weights below 1e300"
        )


def _layout(cfg: DictConfig) -> tuple[str, tuple[tuple[str, tuple[float, ...]], ...] | None]:
    """The layout group of ``cfg``, checked by the environment's own validation of reset options."""

    node = cfg.get("layout")
    if node is None or node.get("options") is None:
        return (str(node.name) if node is not None else "random"), None
    options = OmegaConf.to_container(node.options)
    if not isinstance(options, dict) or not options:
        raise ValueError(f"layout.options must be a mapping of reset options or null, got {options!r}")
    validate_episode_options(options)  # ValueError naming the bad key or value and the valid keys
    pairs = tuple(
        sorted((str(k), tuple(float(x) for x in (v if isinstance(v, list) else [v]))) for k, v in options.items())
    )
    return str(node.name), pairs


@dataclass(frozen=True)
class Novelty1DConfig:
    """One session of the 1-D regional-novelty study (``task=novelty_1d``)."""

    seed: int
    samples: int
    steps: int
    dropout_samples: int


def build_novelty_1d(cfg: DictConfig) -> Novelty1DConfig:
    """The ``novelty_1d`` group of ``cfg`` as a checked :class:`Novelty1DConfig`; ConfigError if invalid."""
    node = cfg.novelty_1d
    p = "novelty_1d."
    study = Novelty1DConfig(
        seed=_int(cfg, "seed", 0, maximum=MAX_SEED),
        samples=_int(node, "samples", 2, p),
        steps=_int(node, "steps", 1, p),
        dropout_samples=_int(node, "dropout_samples", 2, p),
    )
    limits = limits_of(cfg)
    _within("max_train_steps", study.steps, "novelty_1d.steps", limits["max_train_steps"])
    _within("max_batch_size", study.samples, "novelty_1d.samples", limits["max_batch_size"])
    _within("max_decision_samples", study.dropout_samples, "novelty_1d.dropout_samples", limits["max_decision_samples"])
    return study


def task_of(cfg: DictConfig) -> str:
    """``task`` of a composed config; ConfigError unless it is one of :data:`TASKS`."""
    task = cfg.get("task", "navigation")
    if task not in TASKS:
        raise ConfigError(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
    return str(task)


#: Names that become folders (study, experiment): one safe charset, no separators, not starting with '.'.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
#: Their length limit: a folder name's on ext4, XFS and most file systems (MLflow's own limit, 500, is larger).
NAME_LIMIT = 255
#: The largest ``seed``: the evaluation seeds torch with 1_000_000 + seed (plus an episode index for the
#: figures), and ``torch.Generator.manual_seed`` takes at most 2**64 - 1; this bound leaves room for both.
MAX_SEED = 2**63 - 1


def require_given(value: Any, what: str, example: str) -> Any:
    """``value``, unless it is null or an empty (or blank) string: ConfigError, for a path or a name left empty
    would become the working directory (``Path("")`` is ``.``) or the word ``None``."""
    if value is None or (isinstance(value, str) and not value.strip()):
        shown = "null" if value is None else f"empty ({value!r})"
        raise ConfigError(
            f"{what} is {shown}: it must be given (left empty it would be the working directory, or the name "
            f"'None'); e.g. {example}"
        )
    return value


class PathArgumentError(ConfigError, argparse.ArgumentTypeError):
    """A path on a command line that cannot be one: argparse's error for its option, and a ConfigError."""


def path_argument(text: str) -> Path:
    """An output path of a command line option (argparse ``type=``): PathArgumentError for an empty one, which
    ``Path`` would take as ``.``, the working directory."""
    if not text.strip():
        raise PathArgumentError(
            f"{text!r} is an empty path: it would be the working directory; give a folder or file, e.g. /tmp/out"
        )
    return Path(text)


def config_path(cfg: DictConfig, key: str, example: str) -> Path:
    """The path at ``key`` of ``cfg``; ConfigError if it is null, empty or not a string."""
    value = require_given(OmegaConf.select(cfg, key), key, example)
    if not isinstance(value, str):
        raise ConfigError(f"{key} must be a path, got {value!r}; e.g. {example}")
    return Path(value).expanduser()


def check_name(value: Any, what: str) -> str:
    """``value`` as a name that may become a folder; ConfigError unless it is safe (see :data:`NAME_PATTERN`)."""
    name = str(require_given(value, what, f"{what}=my_name-2"))
    if len(name) > NAME_LIMIT:
        raise ConfigError(
            f"{what} is {len(name)} characters long ({name[:40]!r}...); a name that becomes a folder "
            f"has at most {NAME_LIMIT}"
        )
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(
            f"{what}={name!r} cannot name a folder: use only letters, digits, '.', '_' and '-', not "
            "starting with '.' (no '/', no '..', no spaces), e.g. study=my_study-2"
        )
    return name


def check_output_location(path: Path, what: str, allow_external: bool = False) -> None:
    """ConfigError unless ``path`` lies inside the project or the system temp folder (or ``allow_external``),
    no existing part of it is a file (the folder could not be made), and the nearest existing part is writable.

    Creates nothing: run it for every output location before :func:`check_writable`.
    """
    try:
        resolved = Path(path).expanduser().resolve()
        found = next(part for part in (resolved, *resolved.parents) if part.exists())
    except OSError as err:  # a part longer than the file system takes, say
        raise ConfigError(
            f"the {what} location {str(path)[:200]!r} cannot be a folder ({err.strerror}); point it elsewhere"
        ) from None
    if not found.is_dir():  # the nearest existing part: where the folders would be made
        where = "" if found == resolved else f" (its part {str(found)!r} is a file)"
        raise ConfigError(
            f"the {what} location {str(path)!r} is not a folder{where}; point it at a folder, or "
            "at a path that does not exist yet"
        )
    if not os.access(found, os.W_OK | os.X_OK):  # read-only, immutable, or on a read-only file system
        where = "" if found == resolved else f" (its part {str(found)!r}, where its folders would be made, is not)"
        raise ConfigError(
            f"the {what} location {str(path)!r} is not writable{where}; make it writable or point it at another folder"
        )
    if allow_external:
        return
    allowed = (ROOT.resolve(), Path(tempfile.gettempdir()).resolve())
    if not any(resolved.is_relative_to(folder) for folder in allowed):
        shown = repr(str(path)) + ("" if str(resolved) == str(path) else f" (resolved: {str(resolved)!r})")
        raise ConfigError(
            f"the {what} location {shown} lies outside the project ({ROOT}) and the temp folder "
            f"({allowed[1]}); point it inside one of them, or allow any location (e.g. a shared "
            "cluster folder) with paths.allow_external=true"
        )


def allows_external(cfg: DictConfig) -> bool:
    """``paths.allow_external`` of a composed config; ConfigError unless it is true or false."""
    allow = cfg.paths.get("allow_external", False)
    if not isinstance(allow, bool):
        raise ConfigError(f"paths.allow_external must be true or false, got {allow!r}")
    return allow


def check_output_locations(cfg: DictConfig) -> None:
    """Every folder a run of ``cfg`` writes, checked before any is made: the names that become folders
    (study, experiment), the tracking URI, and :func:`check_output_location` for the cache, the tracking
    folder, the experiment's artifact folder and the study's results folder."""
    allow = allows_external(cfg)
    check_name(cfg.study, "study")
    experiment = check_name(cfg.tracking.experiment, "tracking.experiment")
    check_name(cfg.get("setting_name"), "setting_name")
    uri = check_tracking_uri(cfg)
    config_path(cfg, "paths.root", "paths.root=/abs/checkout")
    check_output_location(config_path(cfg, "paths.cache", "paths.cache=/tmp/safenav-cache"), "cache", allow)
    folder = tracking_dir(uri)
    if folder is not None:  # None: a tracking server
        check_output_location(folder, "tracking", allow)
    root = cfg.tracking.artifact_root
    if root is None and folder is not None:
        raise ConfigError(
            f"tracking.artifact_root is null with the local store {uri!r}: MLflow would put every artifact in "
            "./mlruns of the working directory; give an absolute folder, e.g. "
            "tracking.artifact_root=/tmp/safenav-mlruns/artifacts (null is for a tracking server's own store)"
        )
    if root is not None:  # None: a tracking server's own artifact store
        root = require_given(root, "tracking.artifact_root", "tracking.artifact_root=/tmp/safenav-mlruns/artifacts")
        if not Path(str(root)).expanduser().is_absolute():
            raise ConfigError(
                f"tracking.artifact_root={str(root)!r} is a relative path; MLflow records it for "
                f"good, so give an absolute one, e.g. tracking.artifact_root={Path(str(root)).resolve()}"
            )
        check_output_location(Path(str(root)), "MLflow artifact", allow)
        check_output_location(Path(str(root)).expanduser() / experiment, "MLflow artifact", allow)
    check_results_location(cfg)


def check_results_location(cfg: DictConfig) -> Path:
    """``<paths.results>/aggregate/<study>``, the folder ``pipelines.reporting.aggregate`` writes (git-ignored in the
    checkout, apart from the committed results), after checking it."""
    allow = allows_external(cfg)
    study = check_name(cfg.study, "study")
    results = config_path(cfg, "paths.results", "paths.results=/tmp/safenav-results")
    check_output_location(results, "results", allow)
    check_output_location(results / "aggregate" / study, "results", allow)
    return results / "aggregate" / study


#: Tracking URIs the pipeline uses: a local SQLite file, a local file store, an MLflow server, or one of
#: the database servers MLflow stores runs in (``postgresql://``, ``mysql+pymysql://``, ...).
TRACKING_SCHEMES = ("sqlite", "file", "http", "https")
DATABASE_SCHEMES = ("postgresql", "mysql", "mssql")


def check_tracking_uri(cfg: DictConfig) -> str:
    """``tracking.uri`` of ``cfg``; ConfigError unless it is a URI of :data:`TRACKING_SCHEMES`."""
    uri = str(require_given(cfg.tracking.uri, "tracking.uri", "tracking.uri=sqlite:////abs/path/mlflow.db"))
    from_env = os.environ.get("MLFLOW_TRACKING_URI") == uri
    source = " (from the environment variable MLFLOW_TRACKING_URI)" if from_env else ""
    scheme, _, rest = uri.partition(":")
    if scheme.partition("+")[0] in DATABASE_SCHEMES and rest.startswith("//") and len(rest) > 2:
        return uri  # a database server answers for itself
    ok = {
        "sqlite": rest.startswith("///") and len(rest) > 3 and not rest.endswith("/"),
        "file": bool(rest.strip("/")),
        "http": re.fullmatch(r"//([^/\s:\[\]]+|\[[0-9a-fA-F:]+\])(:\d+)?(/\S*)?", rest) is not None,
    }
    ok["https"] = ok["http"]
    if scheme not in TRACKING_SCHEMES or not ok[scheme]:
        fix = " (unset it, or set it to one of these)" if from_env else ""
        raise ConfigError(
            f"tracking.uri={uri!r}{source} is not a tracking URI this pipeline uses; valid forms: "
            "sqlite:////abs/path/mlflow.db (a local file), file:///abs/folder, http://HOST:PORT "
            f"(an MLflow server, with tracking=server), postgresql://HOST/DB{fix}"
        )
    if scheme == "file" and tracking_dir(uri) is None:
        raise ConfigError(
            f"tracking.uri={uri!r}{source} names a file on another host; use file:///abs/folder "
            "or an MLflow server, http://HOST:PORT"
        )
    if scheme == "sqlite":
        _check_sqlite_file(uri, source)
    if scheme == "file" and os.environ.get(FILE_STORE_SWITCH, "true").strip().lower() not in ("true", "1"):
        raise ConfigError(
            f"tracking.uri={uri!r}{source} is an MLflow file store, which the environment variable "
            f"{FILE_STORE_SWITCH}={os.environ[FILE_STORE_SWITCH]!r} turns off; unset it, or use "
            "sqlite:////abs/path/mlflow.db"
        )
    return uri


#: The environment variable without which MLflow refuses its (retired) file store; the pipeline sets it to true
#: for a ``file:`` URI unless it is set otherwise (see :func:`pipelines.running.tracking.mlflow_client`).
FILE_STORE_SWITCH = "MLFLOW_ALLOW_FILE_STORE"


def _check_sqlite_file(uri: str, source: str) -> None:
    """ConfigError unless a ``sqlite:///`` URI names a file that outlives the run: not an in-memory database
    (every run lost at exit), not a folder."""
    path, _, query = uri.removeprefix("sqlite:///").partition("?")
    if path.startswith(":memory:") or path.startswith("file::memory:") or "mode=memory" in query:
        raise ConfigError(
            f"tracking.uri={uri!r}{source} is an in-memory SQLite database: every run would be lost when the "
            "process ends (and its artifacts orphaned); name a file, e.g. tracking.uri=sqlite:////abs/path/mlflow.db"
        )
    if any(flag in query.split("&") for flag in ("mode=ro", "immutable=1")):
        raise ConfigError(
            f"tracking.uri={uri!r}{source} opens the store read-only: no run could be written; leave out "
            f"'?{query}', e.g. tracking.uri=sqlite:///{path}"
        )
    if Path(path).expanduser().is_dir():
        raise ConfigError(
            f"tracking.uri={uri!r}{source} names the folder {path!r}, not an SQLite file; name a file in it, "
            f"e.g. tracking.uri=sqlite:///{Path(path) / 'mlflow.db'}"
        )


def lock_timeout(cfg: DictConfig) -> float:
    """``tracking.lock_timeout_s`` of ``cfg`` in seconds; ConfigError unless a number >= 0."""
    wait = cfg.tracking.get("lock_timeout_s", 30)
    if isinstance(wait, bool) or not isinstance(wait, int | float) or not 0 <= wait < float("inf"):
        raise ConfigError(f"tracking.lock_timeout_s must be a number of seconds >= 0, got {wait!r}")
    return float(wait)


def check_writable(path: Path, what: str) -> None:
    """ConfigError unless ``path`` (a folder) can be created and written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise ConfigError(
            f"the {what} location {str(path)!r} is not writable ({err.strerror}); "
            f"point it elsewhere, e.g. paths.cache=/tmp/safenav-cache"
        ) from None


def tracking_dir(uri: str) -> Path | None:
    """The folder of a ``sqlite:///`` or ``file:`` tracking URI (None for a server, or a file on another host)."""
    if uri.startswith("sqlite:///"):
        return Path(uri.removeprefix("sqlite:///")).parent
    if uri.startswith("file:"):
        parsed = urlsplit(uri)
        if parsed.netloc not in ("", "localhost"):
            return None
        return Path(unquote(parsed.path))  # file:///abs/path keeps its leading slash; file:rel stays relative
    return None


#: While a driver plans several sweeps (pipelines.planning.plan.shared_composition): a function that gives the
#: config :func:`compose_config` composes for the same overrides, from parts it shares with the other
#: compositions, or None when it cannot (compose_config then composes it as always, and names any problem).
FAST_COMPOSE: contextvars.ContextVar[Any] = contextvars.ContextVar("fast_compose", default=None)
