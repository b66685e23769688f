"""Where a results folder came from (``provenance.json``), and whether it is still current (``reproduce --status``).

:class:`Provenance` is the commit and the job code of a run: the code hash of every kind
(:func:`pipelines.kinds.code_version`, part of every cache key) and one hash of them all.
Its :meth:`Provenance.text` goes into every table, claims file and figure title, beside
the budget and the seed count.

:func:`write` puts a ``provenance.json`` into each folder a reproduce run wrote (the folders
of :func:`pipelines.planning.studies.folders`): the commit and a dirty flag, the code hash
of every kind, the budget, the command and every override, package versions, the machine,
the wall time, and for each study whose results make the folder's files its sizes, seeds,
MLflow experiment and parent run (``mlflow``, with the store), and under ``studies`` its
overrides, sweep command and the code hash of each kind it planned. :func:`status` compares those hashes with the checkout's: it reads files only
(no planning, no MLflow), so it takes seconds.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from pipelines.kinds import code_version, get, registry
from pipelines.planning.config import ROOT
from pipelines.running.progress import shell_command
from pipelines.running.tracking import git_commit

FILE = "provenance.json"
SCHEMA = 1
#: The packages whose versions a provenance names (``python`` is the interpreter's).
PACKAGES = ("torch", "numpy", "mlflow", "hydra-core", "gymnasium", "numba", "pandas")


@dataclass(frozen=True)
class Provenance:
    """The commit (``unknown`` outside a git checkout) and the job code (kind -> code hash) of a run."""

    commit: str
    dirty: bool | None
    code: dict[str, str]

    @classmethod
    def of_checkout(cls) -> Provenance:
        """HEAD (dirty when a tracked file outside results/ differs from it) and the code hash of every kind."""
        found = git_commit(ignore=("results",))
        commit = found.removesuffix("-dirty")
        return cls(commit, None if commit == "unknown" else found.endswith("-dirty"), current_code())

    @property
    def code_hash(self) -> str:
        """One hash of every kind's code hash: equal hashes, equal job code."""
        return hashlib.sha256(json.dumps(self.code, sort_keys=True).encode()).hexdigest()[:12]

    @property
    def short_commit(self) -> str:
        return self.commit[:10] + ("-dirty" if self.dirty else "")

    def text(self, quote: str = "`") -> str:
        """``commit `1a2b3c4d5e`, job code `0123456789ab``` (``quote=""`` for a figure title)."""
        return f"commit {quote}{self.short_commit}{quote}, job code {quote}{self.code_hash}{quote}"

    def columns(self) -> dict[str, str]:
        """The commit and the job code hash as table columns."""
        return {"commit": self.short_commit, "code_hash": self.code_hash}


def files_version(files: list[str] | tuple[str, ...]) -> str:
    """The code hash of a job that is no sweep kind (a command of its own, e.g. ``pipelines.crowd_baselines``): the
    names and bytes of ``files`` (paths relative to the checkout), 16 hex digits as a kind's code version."""
    digest = hashlib.sha256()
    for name in files:
        digest.update(name.encode())
        path = ROOT / name
        digest.update(path.read_bytes() if path.is_file() else b"<missing>")
    return digest.hexdigest()[:16]


def current_code() -> dict[str, str]:
    """The checkout's code hash of every kind, in the registry's order."""
    return {kind: code_version(kind) for kind in registry()}


def shown(text: str) -> str:
    """``text`` with the checkout's own path written as ``<checkout>`` (no machine path goes into the results)."""
    return text.replace(str(ROOT), "<checkout>")


def packages() -> dict[str, str | None]:
    """The version of each package of :data:`PACKAGES` (None if not installed) and of Python."""
    found: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return {**found, "python": platform.python_version()}


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (the platform's processor name elsewhere)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Model", "Hardware") and value.strip():
            return value.strip()
    return platform.processor() or "unknown"


def machine() -> dict[str, Any]:
    """The CPU model, its cores (all, and those this process may use), the architecture and torch's CPU kernels."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "architecture": platform.machine(),
        "system": platform.system(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }


def _sizes(plan) -> dict[str, list[dict[str, Any]]]:
    """The distinct sizes of a plan's jobs: their budgets (and the 1-D study's settings), as composed."""
    found: dict[str, list[dict[str, Any]]] = {}
    for spec in plan.jobs:
        key = "novelty_1d" if get(spec.kind).task == "novelty_1d" else "budget"
        value = spec.resolved.get(key)
        if isinstance(value, dict) and value not in found.setdefault(key, []):
            found[key].append(value)
    return found


def study_entry(study, plan, overrides: list[str], parent_run: str | None, wall_s: float, computed: int) -> dict:
    """What a provenance says of one study of a run: ``study`` a :class:`pipelines.planning.studies.Study`, ``plan``
    its :class:`pipelines.sweep.Plan` (every job's code hash is the one its cache key holds)."""
    return {
        "role": study.role,
        "experiment": plan.settings["experiment"],
        "parent_run": parent_run,
        "seeds": sorted({spec.job.seed for spec in plan.jobs}),
        "overrides": [shown(o) for o in overrides],
        "command": shown(shell_command("pipelines.sweep", overrides)),
        "sizes": _sizes(plan),
        "kinds": {kind: specs[0].code for kind, specs in plan.by_kind.items() if specs},
        "jobs": len(plan.jobs),
        "computed": computed,
        "wall_time_s": round(wall_s, 1),
    }


def run_header(
    provenance: Provenance, command: str, budget: str, overrides: list[str], wall_s: float, tracking_uri: str
) -> dict[str, Any]:
    """What a provenance says of the whole run (every folder's file starts with it)."""
    return {
        "schema": SCHEMA,
        "commit": provenance.commit,
        "dirty": provenance.dirty,
        "code_hash": provenance.code_hash,
        "code_versions": dict(provenance.code),
        "budget": budget,
        "command": shown(command),
        "overrides": [shown(o) for o in overrides],
        "packages": packages(),
        "machine": machine(),
        "finished": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "wall_time_s": round(wall_s, 1),
        "tracking_uri": shown(tracking_uri),
    }


#: What a folder's provenance gives per study at its top level (``{study: value}``); ``mlflow`` holds the
#: experiments and parent runs; the rest of each study's entry is under ``studies``.
BY_STUDY = ("sizes", "seeds")
MLFLOW = ("experiment", "parent_run")


def folder_data(folder: str, header: dict[str, Any], entries: dict[str, dict]) -> dict[str, Any]:
    """The provenance of one folder made by the studies of ``entries`` (:func:`study_entry`) in the run of
    ``header`` (:func:`run_header`)."""
    head = {k: v for k, v in header.items() if k != "tracking_uri"}
    experiments = {name: {k: entry.get(k) for k in MLFLOW} for name, entry in entries.items()}
    return {
        **head,
        "folder": folder,
        **{key: {name: entry.get(key) for name, entry in entries.items()} for key in BY_STUDY},
        "mlflow": {"tracking_uri": header.get("tracking_uri"), "experiments": experiments},
        "studies": {n: {k: v for k, v in e.items() if k not in (*BY_STUDY, *MLFLOW)} for n, e in entries.items()},
    }


def write(out: Path, header: dict[str, Any], entries: dict[str, dict], folders: dict[str, list[str]]) -> list[Path]:
    """``provenance.json`` into each folder of ``folders`` (relative to ``out``, with the studies whose results make
    it): :func:`folder_data` of those studies' entries. Returns the files written."""
    written = []
    for folder, names in folders.items():
        path = out / folder / FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        data = folder_data(folder, header, {n: entries[n] for n in names if n in entries})
        path.write_text(json.dumps(data, indent=2) + "\n")
        written.append(path)
    return written


def write_entry(folder: Path, header: dict[str, Any], name: str, entry: dict[str, Any]) -> Path:
    """The provenance of a command of its own (``name``, :func:`run_header` and its entry) into ``folder``, beside
    the entries other commands wrote there (``results/crowd/``: the baselines and the crowd study), which keep
    their own commits and commands; the file's header is this run's. ValueError if the folder holds a
    provenance.json that is no provenance (it is not overwritten)."""
    found = read(folder)
    entries: dict[str, dict] = {}
    for other, kept in ((found or {}).get("studies") or {}).items():
        if other == name:
            continue
        experiment = ((found.get("mlflow") or {}).get("experiments") or {}).get(other) or {}
        entries[other] = {**kept, **{k: (found.get(k) or {}).get(other) for k in BY_STUDY}, **experiment}
        entries[other].setdefault("commit", found.get("commit"))
    entries[name] = entry
    path = folder / FILE
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(folder_data(folder.name, header, entries), indent=2) + "\n")
    return path


def read(folder: Path) -> dict[str, Any] | None:
    """A folder's provenance (None without one); ValueError if the file is no provenance."""
    path = folder / FILE
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or not isinstance(data.get("studies"), dict):
        raise ValueError(f"{path} holds no studies")
    return data


@dataclass(frozen=True)
class FolderStatus:
    """One results folder against the checkout: ``current``, ``stale`` or ``unknown`` (which is stale too)."""

    folder: str
    state: str
    #: the kinds (of the folder's studies) whose code hash differs from the checkout's
    changed: tuple[str, ...] = ()
    #: the folder's studies its provenance does not name
    missing: tuple[str, ...] = ()
    #: why it is unknown
    reason: str = ""
    made: str = ""
    #: the kernels that made its numbers: torch's CPU capability, the CPU model and torch's version, as its
    #: provenance records them (:func:`kernels_of`; "" if it records none)
    kernels: str = ""

    @property
    def current(self) -> bool:
        return self.state == "current"

    def line(self, shown_path: str) -> str:
        if self.state == "unknown":
            return f"{shown_path}: unknown ({self.reason}), stale"
        if self.current:
            return f"{shown_path}: current ({self.made})"
        why = []
        if self.changed:
            why.append(f"the job code of {', '.join(self.changed)} changed")
        if self.missing:
            why.append(f"its provenance names no study {', '.join(self.missing)}")
        return f"{shown_path}: stale: {'; '.join(why)} (made at {self.made})"


def folder_status(path: Path, folder: str, studies: list[str], code: dict[str, str]) -> FolderStatus:
    """``path`` (the folder ``folder`` of a results folder, made by ``studies``) against the job code ``code``."""
    try:
        data = read(path)
    except (OSError, ValueError) as err:  # json.JSONDecodeError is a ValueError
        return FolderStatus(folder, "unknown", reason=f"{FILE} unreadable: {err}")
    if data is None:
        return FolderStatus(folder, "unknown", reason=f"no {FILE}")
    recorded = data["studies"]
    changed = sorted(
        {
            kind
            for name in studies
            for kind, version in (recorded.get(name) or {}).get("kinds", {}).items()
            if _current(kind, recorded.get(name) or {}, code) != version
        }
    )
    missing = tuple(name for name in studies if name not in recorded)
    commit = str(data.get("commit", "unknown"))[:10] + ("-dirty" if data.get("dirty") else "")
    made = f"commit {commit}, budget {data.get('budget', 'unknown')}, job code {data.get('code_hash', 'unknown')}"
    state = "stale" if changed or missing else "current"
    return FolderStatus(folder, state, tuple(changed), missing, made=made, kernels=kernels_of(data))


def kernels_of(data: dict[str, Any]) -> str:
    """Which float kernels a provenance's numbers came from: torch's CPU capability, the CPU model and torch's
    version (each picks kernels: the golden sessions differ between AVX-512 Intel and AVX-512 AMD); "" if it
    records no capability."""
    found = data.get("machine") or {}
    capability = found.get("torch_cpu_capability")
    if not capability:
        return ""
    torch_version = (data.get("packages") or {}).get("torch")
    return f"{capability} on {found.get('cpu', 'an unknown CPU')}, torch {torch_version or 'unknown'}"


def _current(kind: str, entry: dict[str, Any], code: dict[str, str]) -> str | None:
    """The checkout's code hash of ``kind``: a sweep kind's, or for a command of its own the hash of the files its
    entry names (``code_files``)."""
    if kind in code or "code_files" not in entry:
        return code.get(kind)
    return files_version(entry["code_files"])


def own_folders(out: Path, folders: dict[str, list[str]]) -> dict[str, list[str]]:
    """The folders under ``out`` that no study of ``folders`` writes but that hold a ``provenance.json`` of a
    command of their own (``results/crowd/``), with the studies it names."""
    found = {}
    for path in sorted(out.glob(f"*/{FILE}")):
        name = path.parent.name
        if name in folders:
            continue
        try:
            data = read(path.parent)
        except (OSError, ValueError):
            data = None  # folder_status says why it is unknown
        found[name] = list((data or {}).get("studies", {}))
    return found


def status(out: Path, folders: dict[str, list[str]], code: dict[str, str] | None = None) -> list[FolderStatus]:
    """Each folder of ``folders`` (relative to the results folder ``out``, with the studies that make it), then each
    folder of a command of its own (:func:`own_folders`), against the checkout's job code (or ``code``)."""
    code = current_code() if code is None else code
    every = {**folders, **own_folders(out, folders)}
    return [folder_status(out / folder, folder, names, code) for folder, names in every.items()]


def shown_path(path: Path) -> str:
    """``path`` relative to the checkout when inside it."""
    try:
        return str(path.resolve().relative_to(ROOT.resolve())) or "."
    except ValueError:
        return str(path)


def status_lines(out: Path, folders: dict[str, list[str]], only: set[str] | None = None) -> list[str]:
    """What ``reproduce --status`` prints: one line per folder (of ``only``, if given), then the count of stale
    ones. ``folders`` are those of every study, so that no study's folder is taken for a command's own."""
    found = [s for s in status(out, folders) if only is None or s.folder in only]
    lines = [s.line(shown_path(out / s.folder)) for s in found]
    stale = sum(not s.current for s in found)
    commit = Provenance.of_checkout()
    lines.append(
        f"{len(found) - stale} current, {stale} stale of {len(found)} results folders, against the checkout "
        f"({commit.text('')})"
    )
    here = kernels_of({"machine": machine(), "packages": packages()})
    other = sorted({s.kernels for s in found if s.kernels and s.kernels != here})
    if other:
        lines.append(
            f"note: made with torch's kernels for {'; '.join(other)}, this machine's are for {here}: remade here, "
            "the float sums may differ in their last bits, and a paper-budget session whose decision flips parts "
            "from the committed one (its numbers move within the seeds' spread; results/README.md, 'Across "
            "machines')"
        )
    return lines
