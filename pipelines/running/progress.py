"""What a sweep is about to do, before it does it: the plan of each study, what is cached, a time estimate.

The estimate comes from measured costs: every finished job records its compute
time (``compute_s``, wall seconds) in its cache entry's ``result.json``. A job to
compute is estimated by the median of the past jobs of the same kind and size (for
a training: its budget, whether it uses the variance penalty, the pedestrian and the
ensemble's member count; for an evaluation, a detection or a battery: its episode
count, penalty and pedestrian). Where the
cache holds no such job (a fresh clone's empty cache), the reference time of its kind
and size is taken instead: one job of each, measured on one core by
``benchmarks/job_times.py`` into ``results/benchmarks/job_times.json``
(:func:`reference_costs`); the estimate names that file and its machine. A job neither
knows is "unknown". Several studies run one after another (``make reproduce``) get a
total (:func:`total_lines`), each job counted once.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import statistics
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.kinds import JobSpec, jsonable
from pipelines.planning.config import ROOT

Signature = tuple[Any, ...]
#: The reference times' file: ``results/benchmarks/<REFERENCE_NAME>.json`` (``benchmarks/job_times.py``).
REFERENCE_NAME = "job_times"
REFERENCE = ROOT / "results" / "benchmarks" / f"{REFERENCE_NAME}.json"


def signature(kind: str, key_inputs: dict[str, Any]) -> Signature:
    """What a job's cost depends on, from its key_inputs config (a planned job's, or as written to ``result.json``)."""
    env = key_inputs.get("env")
    if kind == "session":
        t = key_inputs.get("training") or {}
        aware = bool(_value(t, "lambda_var_start") or _value(t, "lambda_var_end"))
        return (
            kind,
            _value(t, "num_cycles"),
            _value(t, "episodes_per_cycle"),
            _value(t, "train_steps_per_cycle"),
            aware,
            _value(env, "pedestrian"),
            (_value(key_inputs, "ensemble") or {}).get("num_members"),
        )
    if kind in ("evaluate", "detect", "battery", "evaluate_untrained", "evaluate_without_variance"):
        return (
            kind,
            _value(key_inputs, "eval_episodes"),
            bool(_value(key_inputs, "eval_lambda_var")),
            _value(env, "pedestrian"),
        )
    if kind == "novelty_1d":
        return (kind, _value(key_inputs, "samples"), _value(key_inputs, "steps"), _value(key_inputs, "dropout_samples"))
    return (kind,)


def _value(node: Any, name: str) -> Any:
    """``node[name]`` of a dict or ``node.name`` of a dataclass, as JSON has it (:func:`jsonable`; None if absent):
    a planned job's value as its ``result.json`` records it, without converting all its key inputs."""
    value = node.get(name) if isinstance(node, dict) else getattr(node, name, None)
    return jsonable(value)


def is_cached(spec: JobSpec) -> bool:
    """True if the job has a finished cache entry (not verified here: the run checks it before use)."""
    return (spec.path / "result.json").is_file()


def past_costs(cache: Path, kinds: set[str]) -> dict[Signature, list[float]]:
    """Compute times (s) of the finished jobs of ``kinds`` in ``cache``, by :func:`signature`."""
    costs: dict[Signature, list[float]] = defaultdict(list)
    for kind in sorted(kinds):
        for path in (cache / kind).glob("*/result.json"):
            try:
                result = json.loads(path.read_text())
                seconds = result.get("compute_s")
                if isinstance(seconds, int | float):
                    costs[signature(kind, result.get("config") or {})].append(float(seconds))
            except (OSError, ValueError, AttributeError):
                continue  # an unreadable entry is the run's business (it is checked and recomputed there)
    return costs


@dataclass(frozen=True)
class Reference:
    """Reference compute times (s) by :func:`signature`, and where they were measured (for the estimate's words)."""

    seconds: dict[Signature, float]
    source: str


def reference_costs(path: Path | None = None) -> Reference | None:
    """The reference times of ``path`` (default :data:`REFERENCE`), None if it is missing or unreadable (the
    estimate then says "unknown" for jobs the cache does not know, as it would without the file)."""
    path = REFERENCE if path is None else path
    try:
        data = json.loads(path.read_text())
        seconds = {}
        for row in data["signatures"]:
            value = float(row["compute_s"])
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"compute_s {row['compute_s']!r}")
            seconds[tuple(_hashable(part) for part in row["signature"])] = value
        commit = (data.get("git") or {}).get("commit")
        cpu = (data.get("machine") or {}).get("cpu_model")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    made = f"at commit {str(commit)[:10]}" if commit else "at an unknown commit"
    return Reference(seconds, f"{where}, one job of each measured on {cpu or 'an unknown CPU'} {made}")


def _hashable(part: Any) -> Any:
    """A signature's part as JSON read it back: a list (JSON's tuple) as a tuple again."""
    return tuple(_hashable(p) for p in part) if isinstance(part, list) else part


def workers(n_jobs: int, launcher: dict[str, Any]) -> int | None:
    """How many jobs run at once (None: a cluster's, unknown here)."""
    if launcher.get("name") != "local":
        return None
    cores = os.cpu_count() or 1
    return max(1, min(cores, n_jobs) if n_jobs > 0 else cores + 1 + n_jobs)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


@dataclass(frozen=True)
class Estimate:
    """Jobs of a plan cached and to compute, and the time to compute them (from past jobs of the same kind and
    size: ``known`` jobs, ``referenced`` of them from the reference times of ``reference``; ``unknown`` ones
    neither knows) on ``workers`` (None: a cluster's)."""

    cached: int
    todo: int
    seconds: float
    known: int
    unknown: int
    workers: int | None
    referenced: int = 0
    reference: str = ""


def _estimate(plan, skip: set[str] | frozenset[str] = frozenset()) -> tuple[Estimate, set[str]]:
    """The :class:`Estimate` of a plan's jobs but those whose keys are in ``skip``, and the keys of its jobs."""
    todo: list[list[JobSpec]] = []
    keys: set[str] = set()
    cached = 0
    for group in plan.groups:
        todo.append([])
        for spec in group:
            key = plan.key_of(spec) if hasattr(plan, "key_of") else spec.key  # it hashes the whole configuration
            keys.add(key)
            if key in skip:
                continue
            if (spec.cache_dir / spec.kind / key / "result.json").is_file():  # is_cached(spec)
                cached += 1
            else:
                todo[-1].append(spec)
    count = sum(len(t) for t in todo)
    at_once = workers(plan.settings["n_jobs"], plan.settings["launcher"])
    if count == 0:
        return Estimate(cached, 0, 0.0, 0, 0, at_once), keys
    costs = past_costs(plan.settings["cache"], {spec.kind for group in todo for spec in group})
    reference = reference_costs()
    total, unknown, known_jobs, referenced = 0.0, 0, 0, 0
    for group in todo:
        times = []
        for spec in group:
            sig = signature(spec.kind, spec.key_inputs)
            past = costs.get(sig)
            if past:
                times.append(statistics.median(past))
            elif reference is not None and sig in reference.seconds:
                times.append(reference.seconds[sig])
                referenced += 1
            else:
                unknown += 1
        known_jobs += len(times)
        if times:  # a group takes its share of the workers' time, and at least its longest job
            total += max(sum(times) / (at_once or 1), max(times))
    source = reference.source if referenced and reference is not None else ""
    return Estimate(cached, count, total, known_jobs, unknown, at_once, referenced, source), keys


def _words(e: Estimate, where: str | None = None, unknown: str = "") -> str:
    """The estimate as words: ``where`` the jobs run (default: on its workers), ``unknown`` what is unknown."""
    if e.todo == 0:
        return "nothing to compute"
    if e.known == 0:
        return "time unknown (no finished job of the same kind and size in the cache yet, and no reference time)"
    if where is None:
        where = f"on {e.workers} worker(s)" if e.workers else "on one worker (the cluster's size is unknown here)"
    if e.referenced == e.known:
        text = f"about {_duration(e.seconds)} {where}, from reference times of the same kind and size ({e.reference})"
    else:
        text = (
            f"about {_duration(e.seconds)} {where}, from the median compute time of past jobs of the same kind and size"
        )
        if e.referenced:
            text += f" ({e.referenced} job(s) from reference times: {e.reference})"
    if e.unknown:
        text = f"at least {text}; unknown for {e.unknown} job(s) with no past or reference time at this size{unknown}"
    return text


def estimate(plan) -> tuple[int, int, str]:
    """(jobs cached, jobs to compute, the estimate of the time to compute them as words)."""
    e, _ = _estimate(plan)
    return e.cached, e.todo, _words(e)


def total_lines(plans: dict[str, Any]) -> list[str]:
    """The plan of several studies run one after another (``plans``, by name, in their order): the jobs of them
    all, cached and to compute, and the estimate of the total time, which says for which studies it is unknown.
    A job that several studies plan counts once: the first computes it, the others find it cached."""
    seen: set[str] = set()
    parts: dict[str, Estimate] = {}
    for name, plan in plans.items():
        parts[name], keys = _estimate(plan, frozenset(seen))
        seen |= keys
    e = Estimate(
        sum(p.cached for p in parts.values()),
        sum(p.todo for p in parts.values()),
        sum(p.seconds for p in parts.values()),
        sum(p.known for p in parts.values()),
        sum(p.unknown for p in parts.values()),
        None,
        sum(p.referenced for p in parts.values()),
        next((p.reference for p in parts.values() if p.reference), ""),
    )
    at_once = {p.workers for p in parts.values()}
    where = f"on {at_once.pop()} worker(s)" if len(at_once) == 1 and None not in at_once else "on each study's workers"
    unknown = ", ".join(f"{name} {p.unknown}" for name, p in parts.items() if p.unknown)
    shared = sum(len(plan.jobs) for plan in plans.values()) - len(seen)
    once = f" ({shared} planned by more than one study, counted once)" if shared else ""
    words = _words(e, where, f" ({unknown})" if unknown else "")
    return [
        f"plan total: {len(seen)} jobs of {len(plans)} studies{once}: {e.cached} cached, {e.todo} to compute; {words}"
    ]


def describe(plan) -> str:
    """One line: what the sweep runs (budget, models, scenarios, seeds) and the MLflow experiment."""
    s = plan.settings
    navigation = [spec for spec in plan.trains if spec.kind == "session"]
    parts = [f"budget {', '.join(s.get('budgets') or ['?'])}"]
    if navigation:
        parts.append("models " + ", ".join(sorted({spec.job.model for spec in navigation})))
        scenarios = sorted({str(spec.job.scenario) for spec in plan.evaluations})
        parts.append("scenarios " + ", ".join(scenarios))
    if len(navigation) < len(plan.trains):
        parts.append("task novelty_1d")
    seeds = sorted({spec.job.seed for spec in plan.trains})
    parts.append(f"seeds {_ranges(seeds)}")
    return f"{'; '.join(parts)}; MLflow experiment '{s['experiment']}'"


def _ranges(values: list[int]) -> str:
    if len(values) > 2 and values == list(range(values[0], values[-1] + 1)):
        return f"{values[0]}-{values[-1]}"
    return ",".join(str(v) for v in values)


def plan_lines(name: str, plan) -> list[str]:
    """The plan of one study: what it runs, jobs planned, cached and to compute, and the time estimate."""
    cached, todo, text = estimate(plan)
    kinds = ", ".join(f"{len(specs)} {name}" for name, specs in plan.by_kind.items())
    return [
        f"plan {name}: {describe(plan)}",
        f"plan {name}: {len(plan.jobs)} jobs ({kinds}): {cached} cached, {todo} to compute; {text}",
    ]


def shell_command(module: str, args: list[str]) -> str:
    """``python -m <module> <args>`` quoted so that it pastes into a shell (e.g. ``'seed=range(20)'``)."""
    return " ".join(["python", "-m", module, *(shlex.quote(a) for a in args)])


def check_override_syntax(args: list[str], prog: str) -> str | None:
    """An error message for ``--key value`` style flags given to a Hydra entry point (None if all are key=value).

    Hydra's own error for these is a lexer exception that does not say what to type instead.
    """
    for i, arg in enumerate(args):
        if not arg.startswith("-") or arg in ("-h", "--help", "-m", "--multirun"):
            continue
        name, _, value = arg.lstrip("-").partition("=")
        if not value and i + 1 < len(args) and "=" not in args[i + 1] and not args[i + 1].startswith("-"):
            value = args[i + 1]
        shown = f"{arg} {args[i + 1]}" if value and "=" not in arg else arg
        example = f"{name.replace('-', '_')}={value or 'VALUE'}"
        return (
            f"{prog} takes key=value overrides, not flags: write {example} instead of {shown} "
            f"(`{prog} --help` lists the keys)"
        )
    return None
