"""A sweep's plan: every job of every combination of its overrides, composed and checked before any runs.

The overrides are parsed with Hydra's parser and their sweeps (``range(...)``, ``a,b,c``,
``+scenario=all``) expanded into combinations; each combination's config is composed,
turned into library objects (:func:`pipelines.planning.config.build_job`) and into the
jobs its kinds want (:mod:`pipelines.kinds`), each with its cache key. A bad value of
any combination raises :class:`ConfigError` before anything runs or is written.

Composing every combination on its own (:func:`compose_config`, ``plan(..., fast=False)``)
took minutes for ``make reproduce``'s 1,923 combinations; :class:`_Composer` gives the same
configs from what the combinations share (each distinct choice of config groups merged
once, the plain ``key=value`` overrides set on it), in seconds. ``benchmarks/plan.py``
measures both, ``tests/test_plan_speed.py`` checks that they plan the same jobs.
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
import functools
import hashlib
import itertools
import json
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from hydra import initialize_config_dir
from hydra._internal.config_loader_impl import ConfigLoaderImpl
from hydra._internal.config_repository import IConfigRepository
from hydra._internal.defaults_list import create_defaults_list
from hydra.core.default_element import ConfigDefault, DefaultsTreeNode, GroupDefault
from hydra.core.global_hydra import GlobalHydra
from hydra.core.object_type import ObjectType
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf, ValueNode, open_dict

from pipelines.kinds import JobSpec, check_switches, depth, registry
from pipelines.kinds import requested as kind_requested
from pipelines.kinds import spec as kind_spec
from pipelines.planning.checks import DEFAULT_MODELS, check_scheduler, check_sweep, effective_n_jobs, runs_both_models
from pipelines.planning.config import (
    CONF_DIR,
    FAST_COMPOSE,
    SCENARIOS,
    ConfigError,
    JobConfig,
    apply_model,
    build_jobs,
    check_additions,
    check_targets,
    check_writable,
    compose_config,
    lock_timeout,
    normalize_overrides,
    register_library_defaults,
    task_of,
    tracking_dir,
)
from pipelines.running.tracking import check_store


@dataclass
class Plan:
    """Every job of a sweep, checked, by kind (:mod:`pipelines.kinds`), and the sweep's settings."""

    #: the jobs of each kind, in the order the registry runs the kinds
    by_kind: dict[str, list[JobSpec]]
    settings: dict[str, Any]  # study, n_jobs, progress, tracking, cache
    #: one row per combination of the sweep: its setting, budget, model, seed, scenario and the key of each kind's job
    rows: list[dict[str, Any]] = field(default_factory=list)
    #: whether the configs were derived by the fast path (False: composed one by one, see :func:`plan`)
    fast: bool = False
    #: the key of each planned job, as planning computed it (by the spec's id, with the spec): see :meth:`key_of`
    keys: dict[int, tuple[JobSpec, str]] = field(default_factory=dict, repr=False, compare=False)

    def of(self, kind: str) -> list[JobSpec]:
        return self.by_kind.get(kind, [])

    def key_of(self, spec: JobSpec) -> str:
        """``spec.key``, which hashes the job's whole configuration: computed once, when the plan was made."""
        known = self.keys.get(id(spec))
        return known[1] if known is not None and known[0] is spec else spec.key

    @property
    def trains(self) -> list[JobSpec]:
        """The sessions: trainings, or the 1-D study's sessions."""
        return self.of("session") + self.of("novelty_1d")

    @property
    def evaluations(self) -> list[JobSpec]:
        return self.of("evaluate")

    @property
    def detections(self) -> list[JobSpec]:
        return self.of("detect")

    @property
    def jobs(self) -> list[JobSpec]:
        return [spec for specs in self.by_kind.values() for spec in specs]

    @property
    def groups(self) -> list[list[JobSpec]]:
        """The jobs in the order they can run: each group reads only jobs of the groups before it."""

        levels: dict[int, list[JobSpec]] = {}
        for kind, specs in self.by_kind.items():
            levels.setdefault(depth(kind), []).extend(specs)
        return [levels[d] for d in sorted(levels)]

    @property
    def sweep_hash(self) -> str:
        keys = sorted(self.key_of(spec) for spec in self.jobs)
        return hashlib.sha256(json.dumps(keys).encode()).hexdigest()[:20]


def expand_overrides(overrides: list[str]) -> list[list[str]]:
    """The cartesian product of the sweep overrides, each combination a plain override list."""

    try:
        parsed = OverridesParser.create().parse_overrides(normalize_overrides(overrides))
    except Exception as err:  # noqa: BLE001 - Hydra's parse errors
        raise ConfigError(f"cannot parse the overrides {overrides}: {str(err).splitlines()[0]}") from None
    axes: list[list[str]] = []
    for override in parsed:
        key = override.get_key_element()
        if override.is_sweep_override():
            values = list(override.sweep_string_iterator())
        else:
            values = [override.get_value_element_as_str()]
        if override.key_or_group == "scenario":
            values = [s for v in values for s in (SCENARIOS if v == "all" else [v])]
        axes.append([f"{key}={v}" for v in values])

    if runs_both_models(parsed):
        axes.append([f"model={m}" for m in DEFAULT_MODELS])
    return [list(combo) for combo in itertools.product(*axes)] if axes else [[]]


def _has_scenario(combo: list[str]) -> bool:
    return any(o.lstrip("+").startswith("scenario=") for o in combo)


def _composed_one_by_one(combos: list[list[str]]):
    """(index, composed config, None) of each combination, composing each on its own; a navigation
    combination without a scenario gets ``+scenario=clean`` (it evaluates on the training distribution)."""
    for index, combo in enumerate(combos):
        cfg = compose_config(combo)
        if task_of(cfg) == "navigation" and not _has_scenario(combo):
            cfg = compose_config([*combo, "+scenario=clean"])
        yield index, cfg, None


def plan(overrides: list[str], prepare: bool = True, fast: bool = True) -> Plan:
    """Compose and check every job; ConfigError before anything runs or is written.

    With ``prepare=False`` nothing is created at all (see :func:`prepare_outputs`):
    a driver of several sweeps checks them all before it creates any folder. With ``fast=False`` every
    combination is composed on its own (:func:`compose_config`), as the fast path (:class:`_Composer`, the
    same configs) falls back to when it cannot derive them, or a combination is refused: the error is then
    the one-by-one path's, for the first combination that has it.
    """

    # Size, n_jobs, names and output locations, before anything is expanded or created. Every job has the
    # same paths (checked below), so the first one's are all of them.
    check_sweep(overrides)
    combos = expand_overrides(overrides)
    planned = None
    if fast:
        with contextlib.suppress(_Fallback, ConfigError):
            planned = _planned(combos, (_SHARED.get() or _Composer()).configs(combos), known={})
    derived = planned is not None
    by_kind, rows, settings, budgets, cfg = planned or _planned(combos, _composed_one_by_one(combos))
    lock_timeout(cfg)  # ConfigError unless tracking.lock_timeout_s (the same in every job) is a number >= 0
    check_launcher(settings["launcher"], settings["tracking_uri"])
    check_scheduler(settings["launcher"])  # after check_launcher: an address it refuses is never contacted
    if settings["launcher"]["name"] == "local":  # a Dask cluster runs one job per worker thread
        settings["n_jobs"] = effective_n_jobs(settings["n_jobs"], settings["oversubscribe"])
    settings["budgets"] = sorted(budgets)  # the budget options of the sweep's jobs (tagged on its runs)
    specs = {name: list(of_kind.values()) for name, of_kind in by_kind.items() if of_kind}
    keys = {id(spec): (spec, key) for of_kind in by_kind.values() for key, spec in of_kind.items()}
    checked = Plan(specs, settings, rows, fast=derived, keys=keys)
    if prepare:
        prepare_outputs(checked)
    return checked


def _planned(combos: list[list[str]], configs, known: dict | None = None) -> tuple:
    """The jobs of every combination, from ``configs`` (each combination's index, config and resolved config,
    in any order): (jobs by kind and key, rows, settings, budgets, a config), in the order of ``combos``.
    ``known`` (if given) holds the keys already computed, by :func:`_content` (see :func:`_key_of`)."""
    planned: list[Any] = [None] * len(combos)
    settings: dict[str, Any] = {}
    budgets: set[str] = set()
    cfg = None
    build = build_jobs()
    for index, cfg, resolved in configs:
        resolved = OmegaConf.to_container(cfg) if resolved is None else resolved
        job = build(cfg, resolved)
        budgets.add(str(resolved["budget"].get("name", "custom")))
        settings = _same_settings(settings, _settings_of(resolved))
        planned[index] = _plan_combination(cfg, job, settings, resolved, known)
    by_kind: dict[str, dict[str, JobSpec]] = {name: {} for name in registry()}
    for _, specs in planned:  # a job that several combinations plan is the first one's
        for key, spec in specs:
            by_kind[spec.kind].setdefault(key, spec)
    return by_kind, [row for row, _ in planned], settings, budgets, cfg


def _settings_of(resolved: dict[str, Any]) -> dict[str, Any]:
    """What every job of a sweep must share: study, n_jobs, progress, tracking, launcher and paths."""
    tracking = resolved["tracking"]
    return {
        "study": str(resolved["study"]),
        "n_jobs": resolved["n_jobs"],
        "progress": resolved["progress"],
        "tracking_uri": str(tracking["uri"]),
        "artifact_root": None if tracking["artifact_root"] is None else str(tracking["artifact_root"]),
        "experiment": str(tracking["experiment"]),
        "cache": Path(str(resolved["paths"]["cache"])),
        "lock_timeout_s": tracking.get("lock_timeout_s", 30),
        "launcher": _copied(resolved["launcher"]),
        "oversubscribe": resolved["oversubscribe"],
    }


def _same_settings(settings: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
    """``current``, the settings of one more job; ConfigError unless they equal those of the jobs before it."""
    if settings and current != settings:
        raise ConfigError(
            "study, n_jobs, progress, tracking, launcher and paths must be the same for every job of a sweep"
        )
    if not isinstance(current["progress"], bool):
        raise ConfigError(f"progress must be true or false, got {current['progress']!r}")
    return current


def _plan_combination(
    cfg: DictConfig, job: JobConfig, settings: dict[str, Any], resolved: dict[str, Any], known: dict | None
) -> tuple[dict[str, Any], list[tuple[str, JobSpec]]]:
    """The row of one combination and the jobs its kinds want (key, spec), each kind's after those it reads."""
    task = task_of(cfg)
    size = f"{job.training.num_cycles}x{job.training.episodes_per_cycle}x{job.training.train_steps_per_cycle}"
    row = {
        "setting": str(cfg.get("setting_name", "default")),
        "budget": size,
        "model": job.model,
        "seed": job.seed,
        "scenario": job.scenario if task == "navigation" else None,
    }
    specs: dict[str, JobSpec] = {}
    keys: dict[str, _Upstream] = {}  # kind_spec reads the key of the jobs a job reads; each is computed once
    check_switches(cfg)
    asked = kind_requested(cfg)
    for name, kind in registry().items():  # upstream kinds first
        row[name] = None
        wanted = name in asked or kind.wanted(cfg, job)
        if kind.task != task or not wanted or not set(kind.upstream) <= set(specs):
            continue
        specs[name] = kind_spec(name, job, settings["cache"], cfg, keys, resolved, progress=settings["progress"])
        row[name] = _key_of(specs[name], known)
        keys[name] = _Upstream(row[name])
    return row, [(row[name], spec) for name, spec in specs.items()]


def _key_of(spec: JobSpec, known: dict | None) -> str:
    """``spec.key``; with ``known``, the key of a job planned before whose key inputs pickle to the same bytes
    (the same values: the key turns them into JSON by value), computed once. Sessions and detections are
    planned once per scenario, and their keys were about a third of the time the fast path takes."""
    if known is None:
        return spec.key
    try:
        content = (spec.kind, spec.upstream, spec.code, pickle.dumps(spec.key_inputs, pickle.HIGHEST_PROTOCOL))
    except (pickle.PicklingError, TypeError, AttributeError):
        return spec.key
    if content not in known:
        known[content] = spec.key
    return known[content]


class _Upstream(NamedTuple):
    """What :func:`pipelines.kinds.spec` reads of the spec of a job that another reads: its key."""

    key: str


def prepare_outputs(plan_: Plan) -> None:
    """Create the cache and tracking folders of a checked plan and check the store; ConfigError if unusable."""
    settings = plan_.settings
    wait = settings["lock_timeout_s"]
    check_writable(settings["cache"], "cache")
    folder = tracking_dir(settings["tracking_uri"])
    if folder is not None:
        check_writable(folder, "tracking")
    if settings["artifact_root"] is not None:
        check_writable(Path(settings["artifact_root"]), "MLflow artifact")

    check_store(settings["tracking_uri"], float(wait))


LAUNCHERS = ("local", "dask")
_LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def check_launcher(launcher: dict[str, Any], tracking_uri: str) -> None:
    """ConfigError for an unknown launcher, a Dask launcher without a scheduler address, or a local
    SQLite (or file) store with a cluster on another host, whose workers and users could not reach it."""
    name = launcher.get("name")
    if name not in LAUNCHERS:
        raise ConfigError(f"unknown launcher {name!r}; valid: {list(LAUNCHERS)}")
    if name == "local":
        return
    address = launcher.get("address")
    match = re.fullmatch(r"(tcp|tls)://(\[[0-9a-fA-F:]+\]|[^:/\s]+):(\d+)", str(address))
    if address is None or match is None:
        raise ConfigError(
            f"launcher=dask needs the scheduler's address as launcher.address=tcp://HOST:PORT, got {address!r}"
        )
    timeout = launcher.get("connect_timeout_s", 30)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not 0 < timeout < float("inf"):
        raise ConfigError(f"launcher.connect_timeout_s must be a number of seconds > 0, got {timeout!r}")
    host = match.group(2)
    if host not in _LOOPBACK and tracking_dir(tracking_uri) is not None:
        raise ConfigError(
            f"the Dask scheduler {address} is on another host, but the tracking store {tracking_uri!r} is a local "
            "file that the cluster's machines cannot share: run an MLflow server and use tracking=server "
            "tracking.uri=http://HOST:5000, and put paths.cache on a folder every worker mounts at the same path "
            "(with paths.allow_external=true)"
        )


# -- The fast path: each combination's config derived from what the combinations share ---------------------------


@contextlib.contextmanager
def shared_composition():
    """Plans made inside share one composer (:class:`_Composer`): each config file is read, and each list of
    group overrides merged, once for all of them, and :func:`compose_config` gives its configs from it too (the
    sweep checks' first combination, say). For a driver that plans several sweeps (pipelines.reproduce); the
    config files must not change meanwhile."""
    composer = _SHARED.get()
    if composer is None:
        with contextlib.suppress(_Fallback):  # the plans then compose their configs one by one
            composer = _Composer()
    token = _SHARED.set(composer)
    hook = FAST_COMPOSE.set(None if composer is None else composer.compose)
    try:
        yield
    finally:
        FAST_COMPOSE.reset(hook)
        _SHARED.reset(token)


class _Fallback(Exception):
    """The fast path cannot derive a sweep's configs exactly, or Hydra refused one: compose them one by one."""


def _hydra(call, *args, **kwargs):
    """``call(*args, **kwargs)``, a step of Hydra's composition; any failure is a :class:`_Fallback` (the one-by-one
    path then composes the combination and names the problem as it always has)."""
    try:
        return call(*args, **kwargs)
    except Exception as err:  # noqa: BLE001 - Hydra and OmegaConf raise many types
        raise _Fallback(f"{type(err).__name__}: {err}") from err


class _Loads(IConfigRepository):
    """One composition's view of the config files: each is read and parsed once per plan (by the shared
    repository) and handed to every composition as its own copy, since a composition takes the loaded nodes
    into the config it builds. Within one composition a file is one object, as with Hydra's own cache."""

    def __init__(self, shared: IConfigRepository) -> None:
        self.shared = shared
        self.loaded: dict[str, Any] = {}

    def load_config(self, config_path: str):
        if config_path not in self.loaded:
            self.loaded[config_path] = copy.deepcopy(self.shared.load_config(config_path))
        return self.loaded[config_path]

    def get_schema_source(self):
        return self.shared.get_schema_source()

    def group_exists(self, config_path: str) -> bool:
        return self.shared.group_exists(config_path)

    def config_exists(self, config_path: str) -> bool:
        return self.shared.config_exists(config_path)

    def get_group_options(self, group_name: str, results_filter=ObjectType.CONFIG) -> list[str]:
        return self.shared.get_group_options(group_name, results_filter)

    def get_sources(self):
        return self.shared.get_sources()

    def initialize_sources(self, config_search_path) -> None:
        raise NotImplementedError("the shared repository's sources are fixed for the plan")


@dataclass
class _Base:
    """The config of a combination's group overrides: its defaults list merged (before struct and values)."""

    cfg: DictConfig
    defaults: list[Any]  # Hydra's defaults list (ResultDefault) and tree
    tree: Any

    def writes_under(self, group: str) -> bool:
        return group in self.cfg or any(_under(d.package or "", group) for d in self.defaults)

    @property
    def interpolated(self) -> bool:
        """Whether its defaults choose a group by interpolation (which could read an appended option's choice)."""
        return any(isinstance(n, GroupDefault) and n.is_interpolation() for n in _tree_nodes(self.tree))


@dataclass
class _Member:
    """One combination of a class: its index in the sweep, overrides, and the overrides that split it."""

    index: int
    combo: list[str]
    groups: list[str]
    values: list[str]
    tail: str | None  # the appended group option merged last (see _Composer.factor)
    leaves: list[str]  # its value overrides set on the class's config (see _leaf_overrides)


class _Composer:
    """Each combination's config as :func:`compose_config` composes it, from what the combinations share.

    :func:`compose_config` runs Hydra's whole composition per combination (a tenth of a second or more): a
    defaults list from the group overrides, every file of it loaded and merged, Hydra's own config node
    composed and dropped, the value overrides applied, then resolution. Here, with Hydra's own steps
    (``create_defaults_list``, its merge of the defaults list, ``_apply_overrides_to_config``):

    - every file is loaded once per plan (:class:`_Loads`), and no Hydra node is composed (a config or override
      that touches ``hydra`` falls back);
    - each distinct list of group overrides is merged once (:class:`_Base`), without an appended group option
      (``+scenario=X``) whose defaults are only files under its own package, when Hydra merges them last, or
      before files that write nothing of it and no new top-level key: that option is merged here into the
      resolved config (:meth:`factor`);
    - the combinations that differ only in plain ``key=value`` overrides of leaves that nothing interpolates
      (``seed=3``: :func:`_leaf_overrides`) share one config, composed and resolved for the first; the others
      set their values on it with the same Hydra call, one combination at a time. The config handed out is
      that shared object, good until the next one is asked for; the kinds read it while planning and keep
      only plain values (``tests/test_plan_speed.py`` checks that every study's jobs equal the one-by-one
      path's).

    Resolvers are taken to give the same value every time within a plan, as this project's do.
    """

    def __init__(self) -> None:
        register_library_defaults()
        GlobalHydra.instance().clear()
        try:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                self.loader = GlobalHydra.instance().config_loader()
                _, self.repo = _hydra(self.loader._parse_overrides_and_create_caching_repo, "config", [])
        finally:
            GlobalHydra.instance().clear()
        primary = self.repo.load_config("config")
        if primary is None or "hydra" in primary.config:  # e.g. hydra.searchpath, which the overrides could move
            raise _Fallback("the primary config sets hydra keys")
        self.parser = OverridesParser.create()
        self.parsed: dict[str, Any] = {}
        self.bases: dict[tuple[str, ...], _Base] = {}
        self.tails: dict[str, tuple[str, DictConfig] | None] = {}
        self.additions: set[tuple[str, ...]] = set()
        self.composed: dict[tuple[str, ...], DictConfig | None] = {}

    def parse(self, text: str):
        if text not in self.parsed:
            override = _hydra(self.parser.parse_overrides, [text])[0]
            if override.is_sweep_override() or override.package is not None:
                raise _Fallback(f"{text}: a sweep or a package")
            if override.is_hydra_override() or override.key_or_group.split(".")[0] == "hydra":
                raise _Fallback(f"{text}: a hydra override")
            self.parsed[text] = override
        return self.parsed[text]

    @functools.cache  # noqa: B019 - one composer per plan
    def is_group(self, text: str) -> bool:
        """Hydra's own rule (``Overrides``): a group override names a config group and gives no dict."""
        override = self.parse(text)
        return self.repo.group_exists(override.key_or_group) and not isinstance(override.value(), dict)

    def split(self, combo: list[str]) -> tuple[list[str], list[str]]:
        """(group overrides, value overrides) of a combination, each in its order."""
        groups: list[str] = []
        values: list[str] = []
        for text in normalize_overrides(combo):
            (groups if self.is_group(text) else values).append(text)
        return groups, values

    def base(self, groups: tuple[str, ...]) -> _Base:
        if groups not in self.bases:
            loads = _Loads(self.repo)
            parsed = [self.parse(text) for text in groups]
            found = _hydra(create_defaults_list, loads, "config", parsed, prepend_hydra=False, skip_missing=False)
            if found.config_overrides:
                raise _Fallback(f"value overrides among {groups}")
            cfg = _hydra(self.loader._compose_config_from_defaults_list, defaults=found.defaults, repo=loads)
            if "hydra" in cfg:  # a config that writes into the Hydra node compose() drops
                raise _Fallback("a config writes hydra keys")
            self.bases[groups] = _Base(cfg, found.defaults, found.defaults_tree)
        return self.bases[groups]

    def tail(self, text: str) -> tuple[str, DictConfig] | None:
        """(group, its config) of an appended group option whose defaults are only files under its own package
        and hold no interpolation; None for any other."""
        if text not in self.tails:
            self.tails[text] = None
            override = self.parse(text)
            group = override.key_or_group
            loads = _Loads(self.repo)
            try:
                found = create_defaults_list(loads, None, [override], prepend_hydra=False, skip_missing=False)
                cfg = self.loader._compose_config_from_defaults_list(defaults=found.defaults, repo=loads)
            except Exception:  # noqa: BLE001 - e.g. it overrides another group: not a tail
                return None
            own = all(_under(d.package or "", group) for d in found.defaults)
            if own and _only_files(found.defaults_tree, group) and list(cfg) == [group] and not _interpolations(cfg):
                self.tails[text] = (group, cfg)
        return self.tails[text]

    @functools.cache  # noqa: B019 - one composer per plan
    def factor(self, groups: tuple[str, ...], keys: tuple[str, ...]) -> tuple[tuple[str, ...], str | None]:
        """(the group overrides to compose, the appended option to merge last into their config, or None), for
        a combination of group overrides ``groups`` and value overrides of ``keys`` (``+key`` for an addition).

        Hydra merges an appended option's files after the primary config's, in the order of the appended
        options: the last one's last; the first one's before the others', which may then follow it here
        if they write only top-level keys that exist before them and nothing of its group (:meth:`commutes`).
        """
        appended = [text for text in groups if self.parse(text).is_add()]
        for position in dict.fromkeys((len(appended) - 1, 0)) if appended else ():
            text = appended[position]
            tail = self.tail(text)
            if tail is None:
                continue
            group = tail[0]
            rest = list(groups)
            rest.remove(text)
            base = self.base(tuple(rest))
            independent = (
                not base.writes_under(group)
                and not base.interpolated
                and not any(_under(self.parse(t).key_or_group, group) for t in rest)
                and not any(_under(key.lstrip("+~"), group) for key in keys)
                and not any(key.startswith("+") and "." not in key for key in keys)  # would come after the option
            )
            later = len(appended) - 1 - position
            if independent and (later == 0 or self.commutes(tuple(rest), group, later)):
                return tuple(rest), text
        return tuple(groups), None

    @functools.cache  # noqa: B019 - one composer per plan
    def commutes(self, groups: tuple[str, ...], group: str, later: int) -> bool:
        """Whether the files of the last ``later`` appended options of ``groups`` write only top-level keys that
        the files before them made, and nothing of ``group``: merging ``group`` after them changes nothing."""
        base = self.base(groups)
        children = base.tree.children or []
        selfs = [i for i, c in enumerate(children) if isinstance(c, ConfigDefault) and c.is_self()]
        primary = [i for i, d in enumerate(base.defaults) if d.primary]
        if len(selfs) != 1 or len(children) - selfs[0] - 1 != later or len(primary) != 1:
            return False  # the appended options' files are not simply those after the primary config
        loads = _Loads(self.repo)
        compose = self.loader._compose_config_from_defaults_list
        before = _hydra(compose, defaults=base.defaults[: primary[0] + 1], repo=loads)
        after = _hydra(compose, defaults=base.defaults[primary[0] + 1 :], repo=loads)
        return group not in after and set(after) <= set(before)

    def check_additions(self, combo: list[str]) -> None:
        """:func:`check_additions`, once per distinct set of additions (it reads nothing else without ``++``)."""
        key = tuple(o for o in combo if o.startswith("+") and not o.startswith("+scenario="))
        if key not in self.additions:
            check_additions(combo)
            if not any(o.startswith("++") for o in combo):
                self.additions.add(key)

    def compose(self, overrides: list[str]) -> DictConfig | None:
        """:func:`compose_config` of ``overrides``, or None if it cannot be derived here or is refused (compose_config
        then composes it itself, and says why)."""
        key = tuple(overrides)
        if key not in self.composed:  # the sweep checks compose each study's first combination more than once
            derived = None
            try:
                for _, cfg, resolved in self._derived([(0, list(overrides))]):
                    check_targets(resolved)
                    self.check_additions(list(overrides))
                    derived = cfg  # the class of this one combination is not used again
                    break
            except (_Fallback, ConfigError):
                derived = None
            self.composed[key] = derived
        cfg = self.composed[key]
        return None if cfg is None else copy.deepcopy(cfg)  # the caller's own: compose_config writes into it

    def configs(self, combos: list[list[str]]):
        """(index, config, resolved config) of every combination, grouped by what they share."""
        pending = list(enumerate(combos))
        while pending:
            deferred = []
            for member, cfg, resolved in self._derived(pending):
                if task_of(cfg) == "navigation" and not _has_scenario(member.combo):
                    deferred.append((member.index, [*member.combo, "+scenario=clean"]))
                    continue
                check_targets(resolved)
                self.check_additions(member.combo)
                overwritten = apply_model(cfg, resolved)  # as compose_config does
                yield member.index, cfg, resolved
                for key, value in overwritten.items():  # the config is shared: the next member reads its own
                    cfg.mpc[key] = value
            pending = deferred  # the training distribution's scenario, as compose_config's callers add it

    def _derived(self, pending: list[tuple[int, list[str]]]):
        classes: dict[tuple, list[_Member]] = {}
        for index, combo in pending:
            groups, values = self.split(combo)
            composed, tail = self.factor(tuple(groups), tuple(_key(text) for text in values))
            leaves = _leaf_overrides([self.parse(text) for text in values], values)
            shape = tuple(_key(text) if text in leaves else text for text in values)
            member = _Member(index, combo, groups, values, tail, leaves)
            classes.setdefault((composed, shape, tail is None), []).append(member)
        for (composed, _, _), members in classes.items():
            yield from self._class(composed, members)

    def _class(self, composed: tuple[str, ...], members: list[_Member], fixed=frozenset(), cfg=None):
        """Each member of a class with its config: one shared config (``cfg``, if given: the first member's) on
        which each member sets its leaves. A leaf that is none on the config, or that an interpolation may read,
        is ``fixed``: the members are then split by its value. An interpolation that may read the appended
        option's group gives each its own."""
        first = members[0]
        if cfg is None:
            cfg = self._valued(self.base(composed).cfg, first.values)
        group = self.tail(first.tail)[0] if first.tail is not None else None
        reads = _interpolations(cfg)
        if group is not None and _mentioned(group, reads):
            for member in members:
                own = self._valued(self.base(tuple(member.groups)).cfg, member.values)
                _hydra(OmegaConf.resolve, own)
                yield member, own, OmegaConf.to_container(own)
            return
        free = [_key(text) for text in first.leaves if _key(text) not in fixed]
        newly = {key for key in free if not _leaf(cfg, key) or _mentioned(key, reads)}
        if newly:
            fixed = fixed | newly
            split: dict[tuple[str, ...], list[_Member]] = {}
            for member in members:
                split.setdefault(tuple(t for t in member.leaves if _key(t) in fixed), []).append(member)
            for part in split.values():
                yield from self._class(composed, part, fixed, cfg if part[0] is first else None)
            return
        _hydra(OmegaConf.resolve, cfg)
        yield from self._shared(cfg, members, fixed)

    def _shared(self, cfg: DictConfig, members: list[_Member], fixed: frozenset[str]):
        """The members on one resolved config (composed with the first member's values): the appended option
        merged when it changes, then each leaf whose value differs from the member's before."""
        current: dict[str, Any] = {"tail": None, "container": OmegaConf.to_container(cfg)}
        applied = {_key(text): text for text in members[0].leaves}
        tails = {member.tail: None for member in members}  # in order of appearance
        for member in sorted(members, key=lambda m: list(tails).index(m.tail)):
            if member.tail != current["tail"]:
                _merge_tail(cfg, *self.tail(member.tail))
                current.update(tail=member.tail, container=OmegaConf.to_container(cfg))
            leaves = {_key(text): text for text in member.leaves if _key(text) not in fixed}
            changed = [key for key, text in leaves.items() if applied[key] != text]
            _hydra(ConfigLoaderImpl._apply_overrides_to_config, [self.parse(leaves[key]) for key in changed], cfg)
            applied.update(leaves)
            for key in changed:  # the container follows the config
                _set_leaf(current["container"], key, OmegaConf.select(cfg, key))
            yield member, cfg, _copied(current["container"])

    def _valued(self, base: DictConfig, values: list[str]) -> DictConfig:
        """A copy of ``base`` in struct mode with the value overrides applied, as Hydra applies them."""
        cfg = copy.deepcopy(base)
        OmegaConf.set_struct(cfg, True)
        _hydra(ConfigLoaderImpl._apply_overrides_to_config, [self.parse(text) for text in values], cfg)
        return cfg


_SHARED: contextvars.ContextVar[_Composer | None] = contextvars.ContextVar("shared_composer", default=None)


def _key(text: str) -> str:
    return text.partition("=")[0]


def _mentioned(key: str, interpolations: list[str]) -> bool:
    """Whether any part of a dotted key appears in any of the interpolations (which might then read it)."""
    return any(part in text for text in interpolations for part in key.split("."))


def _under(key: str, group: str) -> bool:
    return key == group or key.startswith(f"{group}.")


def _tree_nodes(tree):
    """Every element of a Hydra defaults tree."""
    yield tree.node
    for child in tree.children or []:
        if isinstance(child, DefaultsTreeNode):
            yield from _tree_nodes(child)
        else:
            yield child


def _only_files(tree, group: str) -> bool:
    """Whether a defaults tree of one appended group holds that group and otherwise only files (no choice that
    anything could override, no interpolation)."""
    nodes = list(_tree_nodes(tree))
    choices = [n for n in nodes if isinstance(n, GroupDefault)]
    files = [n for n in nodes if not isinstance(n, GroupDefault)]
    chosen = len(choices) == 1 and choices[0].get_group_path() == group and not choices[0].is_interpolation()
    return chosen and all(isinstance(n, ConfigDefault) and not n.is_interpolation() for n in files)


def _interpolations(cfg: DictConfig) -> list[str]:
    """Every interpolation of an unresolved config, as its text."""
    found: list[str] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            node = list(node.values())
        if isinstance(node, list):
            for value in node:
                walk(value)
        elif isinstance(node, str) and "${" in node:
            found.append(node)

    walk(OmegaConf.to_container(cfg, resolve=False))
    return found


def _leaf_overrides(parsed: list, values: list[str]) -> list[str]:
    """The value overrides that set one plain value (``key=value``: a number, a bool, null or a string without
    ``$``, ``\\`` or ``???``) on a key that no other value override of the combination touches."""
    keys = [override.key_or_group for override in parsed]
    leaves = []
    for i, (override, text) in enumerate(zip(parsed, values, strict=True)):
        value = override.value()
        plain = not (override.is_add() or override.is_force_add() or override.is_delete())
        simple = value is None or isinstance(value, bool | int | float)
        simple = simple or (isinstance(value, str) and not any(c in value for c in ("$", "\\", "???")))
        alone = not any(j != i and (_under(k, keys[i]) or _under(keys[i], k)) for j, k in enumerate(keys))
        if plain and simple and alone:
            leaves.append(text)
    return leaves


def _leaf(cfg: DictConfig, key: str) -> bool:
    """Whether ``key`` names a plain value of ``cfg`` (no interpolation, no ``???``) under plain nodes."""
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, DictConfig) or node._is_interpolation() or node._is_none() or part not in node:
            return False
        node = node._get_node(part)
    return isinstance(node, ValueNode) and not node._is_interpolation() and not node._is_missing()


def _copied(node: Any) -> Any:
    """A copy of a plain container (dicts, lists and values), as ``copy.deepcopy`` makes it, faster."""
    if isinstance(node, dict):
        return {key: _copied(value) for key, value in node.items()}
    if isinstance(node, list):
        return [_copied(value) for value in node]
    return node


def _set_leaf(container: dict[str, Any], key: str, value: Any) -> None:
    *parents, leaf = key.split(".")
    for part in parents:
        container = container[part]
    container[leaf] = value


def _merge_tail(cfg: DictConfig, group: str, tail: DictConfig) -> None:
    """Put the appended group's config (its only key) into ``cfg``, last, as Hydra merges it."""
    with open_dict(cfg):
        cfg.pop(group, None)
        cfg.merge_with(tail)  # which copies its nodes
