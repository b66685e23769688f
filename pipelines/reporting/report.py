"""One self-contained HTML page per study folder of the results (``report.html``), and ``index.html`` linking them.

    python -m pipelines.report [--results results]        (``make report``)

A page is read from the study folder's own files and adds no number of its own: its
provenance (``provenance.json`` when the folder has one; else what the folder's
``README.md`` or the run record of the results folder's ``README.md`` states), the
claims ledger (``claims.md``), Table 1 beside the paper's (``table1.csv``), per-seed dot
plots with the 95 % CIs of :func:`pipelines.reporting.claims.mean_ci` (``runs.csv``, or a
diagnosis's ``*_runs.csv``), the folder's figures, tables and notes, the settings its
studies change (``conf/studies/<name>.yaml``) and the speed benchmarks
(``results/benchmarks/*.json``, on the index). Which studies write into which folder
comes from the study files (``folder:``, default the study's name).

Every image is inline (a base64 PNG, or an SVG drawn here as a data URI), the styles
and the one script too, and a Content-Security-Policy forbids the page any fetch: it
reads the same offline and in MLflow's artifact view (a sandboxed frame). The script
checks the page once it has loaded (every image decoded, no error, no blocked fetch)
and says so in ``data-check`` on the ``<html>`` element, which the browser tests read.
The index links the pages by relative paths.

The MLflow side (:func:`publish`): each study's parent run gets its folder's files (the
page among them) as artifacts and a readable name; its experiment a description and
tags, and saved views of its runs table showing the columns a reader needs
(:data:`READER_VIEWS`).
"""

from __future__ import annotations

import ast
import base64
import functools
import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
import yaml
from markdown_it import MarkdownIt
from markupsafe import Markup

from pipelines.planning.config import CONF_DIR, ROOT
from pipelines.reporting import failures
from pipelines.reporting.analysis_plan import read_runs_csv
from pipelines.reporting.claims import PAPER_TABLE1, mean_ci
from pipelines.running import tracking

REPORT, INDEX = "report.html", "index.html"
RECORD_BEGIN, RECORD_END = "<!-- reproduce:begin -->", "<!-- reproduce:end -->"
TEMPLATES = Path(__file__).parent / "templates"
ROLES = ("paper", "investigation", "diagnosis", "crowd")
#: Known figures: (section, caption). Any other PNG or SVG of a folder is shown under "Figures" by its name.
FIGURES = {
    "collisions.png": (
        "figures",
        "Fig. 5: collision rate and time to goal per scenario and model (95 % CIs over seeds)",
    ),
    "local_minima.png": ("figures", "Fig. 6: escaping local minima, collision rate of the training episodes per cycle"),
    "novelty_1d.png": ("figures", "Fig. 2: regional novelty in 1-D (MLP ensemble trained on one side only)"),
    "auroc.png": ("figures", "Fixed-state AUROC of the summed variance, every diagnosis cell"),
    "trajectories.png": ("gallery", "Fig. 4: the aware and the unaware agent's trajectories in one noisy episode"),
    "regional_uncertainty.png": ("gallery", "Fig. 3: the aware agent's primitives coloured by Var(P_coll)"),
}
#: File names (lower case) that put a figure into a section other than "Figures".
SECTION_PATTERNS = (
    ("curves", re.compile(r"roc|battery|curve")),
    ("reliability", re.compile(r"reliab|calibrat")),
    ("gallery", re.compile(r"failure|gallery|trajector")),
)
#: The columns of the per-seed dot plots: (column of runs.csv, axis label).
DOT_METRICS = (
    ("collision_rate", "collision rate (per seed)"),
    ("uncertainty_sum_var", "summed variance E(Var(P_coll))"),
)
#: The figures of a benchmark file of labelled runs (session.json) that the index shows.
BENCHMARK_FIGURES = ("session_s", "train_s", "decisions_s", "experience_s", "decisions_per_s")
MODEL_COLOURS = {"aware": "#0072b2", "unaware": "#e69f00"}
#: The saved views of every study's experiment (:func:`pipelines.running.tracking.save_views`): the run kind each
#: shows and its columns, by their MLflow names (metrics as the job kinds log them).
READER_VIEWS = {
    "safenav-evaluations": (
        "safenav · evaluations: collision, goal, summed variance",
        "evaluate",
        ["tags.model", "tags.seed", "tags.scenario", "tags.setting", "tags.budget"],
        ["eval/collision_rate", "eval/goal_rate", "eval/timeout_rate", "eval/uncertainty_sum_var"],
    ),
    "safenav-detection": (
        "safenav · detection: fixed-state AUROC",
        "detect",
        ["tags.model", "tags.seed", "tags.setting", "tags.budget"],
        ["detect/auroc_noise", "detect/auroc_dropped", "detect/auroc_mask_vel", "detect/auroc_mask_pos"],
    ),
    "safenav-training": (
        "safenav · training sessions: final rates",
        "session",
        ["tags.model", "tags.seed", "tags.layout", "tags.setting", "tags.budget"],
        ["train/final_collision_rate", "train/final_goal_rate", "train/experience_steps"],
    ),
}


@dataclass(frozen=True)
class StudyInfo:
    """What a report shows of one study file of ``conf/studies/``."""

    name: str
    role: str
    experiment: str
    folder: str
    description: str
    sweep: tuple[str, ...]
    seeds: dict[str, int]
    budget: dict[str, tuple[str, ...]]
    seed_start: int = 0
    outputs: tuple[str, ...] = ()
    provides: tuple[str, ...] = ()
    diagnosis: dict[str, str] | None = None
    compare: dict[str, str] | None = None
    #: a study run by a command of its own rather than the sweep: the command, and its module's file
    command: str = ""
    source: str = ""

    @property
    def file(self) -> str:
        return self.source or f"conf/studies/{self.name}.yaml"


def load_studies(conf: Path = CONF_DIR) -> dict[str, StudyInfo]:
    """Every study file of ``conf/studies/``: the paper's first, then the investigations, then the diagnosis."""
    found = {}
    for path in sorted((conf / "studies").glob("*.yaml")):
        text = path.read_text()
        data = yaml.safe_load(text) or {}
        header = []
        for line in text.splitlines():
            if not line.startswith("#"):
                break
            header.append(line.lstrip("#").strip())
        found[path.stem] = StudyInfo(
            name=path.stem,
            role=str(data.get("role", "")),
            experiment=str(data.get("experiment", path.stem)),
            folder=str(data.get("folder", path.stem)),
            description=" ".join(header),
            sweep=tuple(data.get("sweep") or ()),
            seeds=dict(data.get("seeds") or {}),
            budget={k: tuple(v) for k, v in (data.get("budget") or {}).items()},
            seed_start=int(data.get("seed_start", 0)),
            outputs=tuple(data.get("outputs") or ()),
            provides=tuple(data.get("provides") or ()),
            diagnosis=data.get("diagnosis"),
            compare=data.get("compare"),
        )
    rank = {role: i for i, role in enumerate(ROLES)}
    return dict(sorted(found.items(), key=lambda item: (rank.get(item[1].role, len(ROLES)), item[0])))


#: The studies made by a command of their own (no study file): name -> (module, folder, the command at the paper
#: size). Each keeps its entry in the folder's provenance.json (:func:`pipelines.reporting.provenance.write_entry`).
COMMAND_STUDIES = {
    "crowd_study": ("pipelines.crowd_study", "crowd", "python -m pipelines.crowd_study (run by make reproduce)"),
    "crowd_baselines": (
        "pipelines.crowd_baselines",
        "crowd",
        "python -m pipelines.crowd_baselines --cases 500 --out results/crowd (make crowd-baselines)",
    ),
}


def command_studies(root: Path = ROOT) -> dict[str, StudyInfo]:
    """:data:`COMMAND_STUDIES`, each described by the first paragraph of its module's docstring (read, not
    imported: the crowd modules load torch)."""
    found = {}
    for name, (module, folder, command) in COMMAND_STUDIES.items():
        source = module.replace(".", "/") + ".py"
        doc = ast.get_docstring(ast.parse((root / source).read_text())) or ""
        found[name] = StudyInfo(
            name=name,
            role="crowd",
            experiment=name,
            folder=folder,
            description=" ".join(doc.split("\n\n")[0].split()),
            sweep=(),
            seeds={},
            budget={},
            command=command,
            source=source,
        )
    return found


def all_studies(conf: Path = CONF_DIR) -> dict[str, StudyInfo]:
    """The study files' studies (:func:`load_studies`), then those of a command of their own."""
    return {**load_studies(conf), **command_studies()}


def study_folders(results: Path, studies: dict[str, StudyInfo]) -> dict[str, list[StudyInfo]]:
    """The study folders under ``results`` that hold files, each with the studies that write into it."""
    folders: dict[str, list[StudyInfo]] = {}
    for study in sorted(studies.values(), key=lambda s: not s.outputs):  # a study with outputs before its side ones
        folders.setdefault(Path(study.folder).as_posix(), []).append(study)
    return {
        name: members
        for name, members in folders.items()
        if (results / name).is_dir() and any(p.is_file() and p.name != REPORT for p in (results / name).iterdir())
    }


def folder_title(name: str, members: list[StudyInfo]) -> str:
    where = "results/" if name == "." else f"results/{name}/"
    return f"{where}: " + ", ".join(s.name for s in members)


# --- text ---------------------------------------------------------------------------------------------------------

_MARKDOWN = MarkdownIt("commonmark", {"html": False}).enable("table")
_VERDICT = re.compile(r"<(td|strong)>(PASS|FAIL|not enough seeds)((?: [^<]*)?)</\1>")


def inline(text: str) -> Markup:
    """One line of Markdown (code spans, emphasis) as HTML."""
    return Markup(_MARKDOWN.renderInline(text))


def markdown(text: str) -> Markup:
    """Markdown as HTML (tables too; raw HTML in it is escaped), each PASS / FAIL verdict marked for its colour."""
    html = _MARKDOWN.render(text)

    def mark(m: re.Match) -> str:
        kind = {"PASS": "pass", "FAIL": "fail"}.get(m.group(2), "none")
        return f'<{m.group(1)} class="verdict {kind}">{m.group(2)}{m.group(3)}</{m.group(1)}>'

    return Markup(_VERDICT.sub(mark, html.replace("<table>", '<table class="md">')))


VERDICT_WORDS = ("PASS", "FAIL", "not enough seeds")


def verdicts(text: str) -> dict[str, dict[str, int]]:
    """Per verdict column of a ledger's tables (a header that starts with "verdict"; a second one of the same name
    numbered): how many rows say PASS, FAIL and "not enough seeds" (a cell may go on with its rule)."""
    found: dict[str, dict[str, int]] = {}
    header: list[str] | None = None
    for line in text.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = [n if cells[:i].count(n) == 0 else f"{n} {cells[:i].count(n) + 1}" for i, n in enumerate(cells)]
            continue
        for name, cell in zip(header, cells, strict=False):
            word = next((w for w in VERDICT_WORDS if cell.startswith(w)), None)
            if name.lower().startswith("verdict") and word is not None:
                found.setdefault(name, dict.fromkeys(VERDICT_WORDS, 0))[word] += 1
    return found


def _shown(value: Any) -> str:
    """A value of provenance.json as one line: dicts as ``key: value; ...``, lists joined (a run of three or more
    consecutive integers as ``first-last``), floats to 4 digits."""
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_shown(v)}" for k, v in value.items())
    integers = isinstance(value, list | tuple) and all(type(v) is int for v in value)
    if integers and len(value) >= 3 and list(value) == list(range(value[0], value[0] + len(value))):
        return f"{value[0]}-{value[-1]} ({len(value)})"
    if isinstance(value, list | tuple):
        return ", ".join(_shown(v) for v in value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


# --- provenance ---------------------------------------------------------------------------------------------------

#: provenance.json's fields, in the order and with the names a page shows them.
PROVENANCE_FIELDS = (
    ("commit", "commit"),
    ("dirty", "uncommitted changes"),
    ("code_versions", "job-code hashes"),
    ("budget", "budget"),
    ("sizes", "sizes"),
    ("seeds", "seeds"),
    ("overrides", "overrides"),
    ("machine", "machine"),
    ("wall_time_s", "wall time"),
    ("mlflow", "MLflow"),
    ("packages", "packages"),
)


def provenance(folder: Path, results: Path, members: list[StudyInfo]) -> dict[str, Any]:
    """The page's provenance header: ``{"source", "rows": [(name, value)], "note": markdown or None}``.

    From the folder's ``provenance.json`` when it has one; else from its own ``README.md`` (a folder made by
    another run says so there), else from the run record of the results folder's ``README.md`` (between the
    ``reproduce:begin`` and ``reproduce:end`` lines), with the lines of this folder's studies."""
    path = folder / "provenance.json"
    if path.is_file():
        data = json.loads(path.read_text())
        rows = [(label, _provenance_value(key, data[key])) for key, label in PROVENANCE_FIELDS if key in data]
        rows += [(key, _shown(v)) for key, v in data.items() if key not in dict(PROVENANCE_FIELDS)]
        return {"source": "provenance.json", "rows": rows, "note": None}
    own = folder / "README.md"
    if folder.resolve() != results.resolve() and own.is_file():
        text = own.read_text()
        source = f"no provenance.json: what {folder.name}/README.md states"
    else:
        text = _record(results / "README.md")
        source = "no provenance.json: the run record in results/README.md (between the reproduce markers)"
        if not text:
            return {"source": "no provenance.json, and no run record in results/README.md", "rows": [], "note": None}
    return {"source": source, "rows": _record_rows(text, members), "note": markdown(text)}


def _provenance_value(key: str, value: Any) -> str:
    if key == "wall_time_s" and isinstance(value, int | float):
        return f"{value / 60:.1f} min ({value:.0f} s)"
    if key == "dirty":
        return "yes" if value else "no"
    return _shown(value)


def _record(readme: Path) -> str:
    text = readme.read_text() if readme.is_file() else ""
    if RECORD_BEGIN not in text or RECORD_END not in text.split(RECORD_BEGIN, 1)[1]:
        return ""
    return text.split(RECORD_BEGIN, 1)[1].split(RECORD_END, 1)[0].strip()


_RECORD_PATTERNS = (
    ("commit", r"commit `([0-9a-f]{7,40}(?:-dirty)?)`"),
    ("job-code hashes", r"job code (?:hash(?:es)? )?((?:[a-z_, ]*`[0-9a-f]{16}`[, ]*)+)"),
    ("budget", r"budget: `([^`]+)`"),
    ("seeds", r"seeds per study: ([^;\n]+)"),
    ("wall time", r"wall time: ([^;\n]+)"),
    ("MLflow store", r"MLflow store: `([^`]+)`"),
)


def _record_rows(text: str, members: list[StudyInfo]) -> list[tuple[str, str]]:
    """What a free-text record states, field by field, and each of the folder's studies' line of it."""
    rows = []
    for label, pattern in _RECORD_PATTERNS:
        found = re.search(pattern, text)
        if found:
            rows.append((label, found.group(1).replace("`", "").strip().rstrip(";,")))
    for study in members:
        line = next((ln for ln in text.splitlines() if f"`{study.name}` (" in ln), None)
        if line is None:
            continue
        experiment = re.search(r"experiment `([^`]+)`", line)
        parent = re.search(r"parent run `([0-9a-f]+)`", line)
        wall = re.search(r"([0-9.]+ min)", line)
        parts = [
            f"experiment {experiment.group(1)}" if experiment else "",
            f"parent run {parent.group(1)}" if parent else "",
            f"{wall.group(1)} in the run" if wall else "",
        ]
        if any(parts):
            rows.append((f"study {study.name}", "; ".join(p for p in parts if p)))
    if not any(label.startswith("study ") for label, _ in rows):
        for label, pattern in (
            ("MLflow experiment", r"experiment `([^`]+)`"),
            ("parent run", r"parent run\s+`([0-9a-f]+)`"),
        ):
            found = re.search(pattern, text)
            if found:
                rows.append((label, found.group(1)))
    return rows


# --- figures ------------------------------------------------------------------------------------------------------


def data_uri(path: Path) -> str:
    kind = "image/svg+xml" if path.suffix == ".svg" else "image/png"
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode()


def _svg_uri(fig) -> str:
    """A matplotlib figure as an SVG data URI: text kept as text, no date, fixed ids (the same data, the same page)."""
    import matplotlib.pyplot as plt  # deferred: matplotlib loads only where a figure is drawn

    buffer = io.BytesIO()
    with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "safenav-report"}):
        fig.savefig(buffer, format="svg", metadata={"Date": None}, bbox_inches="tight")
    plt.close(fig)
    return "data:image/svg+xml;base64," + base64.b64encode(buffer.getvalue()).decode()


def _pyplot():
    import matplotlib  # deferred: matplotlib loads only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib loads only where a figure is drawn

    return plt


def _styled(draw):
    """``draw`` in the pages' style (seaborn's whitegrid, paper context), set for its figure only: a theme set
    for the whole process would restyle every figure drawn after it (the study's own, a second run's)."""

    @functools.wraps(draw)
    def styled(*args, **kwargs):
        import seaborn as sns  # deferred: seaborn (and matplotlib) load only where a figure is drawn

        with sns.axes_style("whitegrid"), sns.plotting_context("paper"):
            return draw(*args, **kwargs)

    return styled


def scenario_order(values) -> list[str]:
    present = {str(v) for v in values}
    return [s for s in PAPER_TABLE1 if s in present] + sorted(present - set(PAPER_TABLE1))


def _dots(ax, runs: pd.DataFrame, metric: str, order: list[str], models: list[str]) -> None:
    """One panel: every seed's value as a dot, per scenario and model, and the mean with its 95 % CI beside them."""
    rng = np.random.default_rng(0)  # the dots' jitter: fixed, so that the same data draw the same page
    width = 0.8 / max(len(models), 1)
    for j, model in enumerate(models):
        colour, legend = MODEL_COLOURS.get(model, f"C{j}"), model  # the legend names a model at its first dots
        for i, scenario in enumerate(order):
            values = runs.loc[(runs["model"] == model) & (runs["scenario"] == scenario), metric].dropna().to_numpy()
            if len(values) == 0:
                continue
            x = i - 0.4 + width * (j + 0.5)
            ax.scatter(
                x - width * 0.15 + rng.uniform(-0.12, 0.12, len(values)) * width,
                values,
                s=9,
                color=colour,
                alpha=0.55,
                linewidths=0,
                label=legend,
            )
            legend = None
            mean, _, ci, _ = mean_ci(values)
            ax.errorbar(
                x + width * 0.25, mean, yerr=0 if math.isnan(ci) else ci, fmt="o", color=colour, ms=4, capsize=3, lw=1.2
            )
    ax.set_xticks(range(len(order)), [s.replace("behaviour_", "ped. ") for s in order], rotation=30, ha="right")


@_styled
def dot_plot(runs: pd.DataFrame, title: str, by: str | None = None) -> str | None:
    """Per-seed dot plots of :data:`DOT_METRICS` by scenario and model (side by side; with ``by``, a row per metric
    and a column per value of it), with each mean and its 95 % CI; None when the runs lack the columns."""
    needed = {"model", "scenario", *(m for m, _ in DOT_METRICS)}
    if runs is None or runs.empty or not needed <= set(runs.columns):
        return None
    plt = _pyplot()
    # the cells in the file's order (the diagnosis writes a budget's sizes smallest first)
    groups = list(pd.unique(runs[by].astype(str))) if by and by in runs.columns else [None]
    order, models = scenario_order(runs["scenario"]), sorted(runs["model"].astype(str).unique())
    if len(groups) == 1:
        fig, axes = plt.subplots(1, len(DOT_METRICS), figsize=(max(7.0, 0.75 * len(order) * len(models)), 3.6))
        cells = [(axes[i], runs, metric, label, groups[0]) for i, (metric, label) in enumerate(DOT_METRICS)]
    else:
        fig, axes = plt.subplots(
            len(DOT_METRICS), len(groups), figsize=(3.1 * len(groups), 6.2), squeeze=False, sharey="row"
        )
        cells = [
            (axes[row][col], runs[runs[by].astype(str) == group], metric, label if col == 0 else "", group)
            for row, (metric, label) in enumerate(DOT_METRICS)
            for col, group in enumerate(groups)
        ]
    for ax, part, metric, label, group in cells:
        _dots(ax, part, metric, order, models)
        ax.set_ylabel(label)
        if group is not None and (metric == DOT_METRICS[0][0] or len(groups) == 1):
            ax.set_title(f"{by} {group}", fontsize=9)
    fig.axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _svg_uri(fig)


@_styled
def auroc_plot(runs: pd.DataFrame, by: str) -> str | None:
    """The fixed-state AUROC of every aware session (a dot per seed) per corruption and value of ``by``, with each
    mean and its 95 % CI; None without ``auroc_*`` columns."""
    columns = [c for c in runs.columns if c.startswith("auroc_")]
    if not columns or "detect_run" not in runs.columns:
        return None
    sessions = runs[runs["model"] == "aware"].drop_duplicates("detect_run")
    long = sessions.melt(id_vars=[by, "seed"], value_vars=columns, var_name="scenario", value_name="auroc")
    long = long.assign(scenario=long["scenario"].str.removeprefix("auroc_"), model=long[by].astype(str))
    plt = _pyplot()
    groups = list(pd.unique(long["model"]))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(columns) * len(groups)), 3.4))
    _dots(ax, long, "auroc", scenario_order(long["scenario"]), groups)
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set_ylabel("fixed-state AUROC (per seed)")
    ax.legend(title=by, fontsize=7, title_fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_ylim(0, 1)
    return _svg_uri(fig)


@_styled
def ratio_plot(table: pd.DataFrame) -> str:
    """Table 1's ratios over training, ours beside the paper's (both columns of table1.csv)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 2.6))
    x = np.arange(len(table))
    ax.bar(x - 0.2, table["ratio_to_training_ours"], 0.4, label="ours", color=MODEL_COLOURS["aware"])
    ax.bar(x + 0.2, table["ratio_to_training_paper"], 0.4, label="paper", color="#999999")
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_xticks(x, table["name"], rotation=20, ha="right", fontsize=7)
    ax.set_ylabel("ratio to training")
    ax.legend(fontsize=7)
    return _svg_uri(fig)


# --- sections -----------------------------------------------------------------------------------------------------


def _number(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float | np.floating):
        return f"{value:.{digits}g}"
    return str(value)


def table1_section(folder: Path) -> dict[str, Any] | None:
    """Table 1 beside the paper's, with both ratios over training, and their plot; None without table1.csv."""
    path = folder / "table1.csv"
    if not path.is_file():
        return None
    table = pd.read_csv(path)
    rows = [
        {
            "name": r.name,
            "ours": f"{_number(r.ours_mean)} ({_number(r.ours_std, 2)})",
            "ci": f"± {_number(r.ours_ci95, 2)}",
            "seeds": r.seeds,
            "paper": "—" if math.isnan(r.paper_mean) else f"{r.paper_mean:g} ({r.paper_std:g})",
            "ratio_ours": _number(r.ratio_to_training_ours),
            "ratio_paper": _number(r.ratio_to_training_paper),
        }
        for r in table.itertuples()
    ]
    budget = str(table["budget"].iloc[0]) if "budget" in table.columns else None
    return {"rows": rows, "plot": ratio_plot(table), "budget": budget}


def runs_files(folder: Path, members: list[StudyInfo]) -> list[tuple[str, pd.DataFrame, str | None]]:
    """The folder's per-run tables: ``runs.csv``, and each diagnosis study's ``<hypothesis>_runs.csv`` with the
    column its cells are told apart by (files written before a rename read with today's names)."""
    found = []
    if (folder / "runs.csv").is_file():
        found.append(("runs.csv", read_runs_csv(folder / "runs.csv"), None))
    for study in members:
        if study.diagnosis:
            path = folder / f"{study.name.removeprefix('diagnosis_')}_runs.csv"
            if path.is_file():
                found.append((path.name, read_runs_csv(path), study.diagnosis.get("by", "setting")))
    return found


def _by_scenario(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs with a ``scenario`` column for the dot plots: the crowd study names its conditions and shifts
    ``test``."""
    if "scenario" not in runs.columns and "test" in runs.columns:
        return runs.rename(columns={"test": "scenario"})
    return runs


def per_seed_section(folder: Path, members: list[StudyInfo]) -> list[dict[str, Any]]:
    """Per runs file: its dot plots (and AUROC plot), and the file as an interactive table."""
    sections = []
    for name, runs, by in runs_files(folder, members):
        seeds = runs["seed"].nunique() if "seed" in runs.columns else 0
        title = f"{name}: one dot per seed ({seeds} seeds), mean and 95 % CI beside"
        sections.append(
            {
                "name": name,
                "dots": dot_plot(_by_scenario(runs), title, by),
                "auroc": auroc_plot(runs, by) if by else None,
                "table": frame_table(runs),
            }
        )
    return sections


def frame_table(frame: pd.DataFrame) -> dict[str, Any]:
    """A CSV's rows as text cells (numbers to 4 digits) for the sortable table of the page."""
    rows = [[_number(v, 4) for v in row] for row in frame.itertuples(index=False)]
    return {"columns": [str(c) for c in frame.columns], "rows": rows}


def figures_section(folder: Path) -> dict[str, list[dict[str, str]]]:
    """The folder's figures (PNG, SVG), each inline, by section: figures, curves, reliability, gallery."""
    sections: dict[str, list[dict[str, str]]] = {"figures": [], "curves": [], "reliability": [], "gallery": []}
    drawn = failure_captions(folder)
    for path in sorted(folder.glob("*.png")) + sorted(folder.glob("*.svg")):
        section, caption = FIGURES.get(path.name, (None, path.name))
        if path.name in drawn:
            section, caption = "gallery", drawn[path.name]
        if section is None:
            lower = path.name.lower()
            section = next((s for s, pattern in SECTION_PATTERNS if pattern.search(lower)), "figures")
        sections[section].append({"file": path.name, "caption": caption, "src": data_uri(path)})
    return sections


def failure_captions(folder: Path) -> dict[str, str]:
    """The failure gallery's drawings (:mod:`pipelines.reporting.failures`) by file: each one's caption, naming its
    run, from the folder's ``failures.csv``."""
    path = folder / failures.FAILURES_CSV
    if not path.is_file():
        return {}
    table = pd.read_csv(path, keep_default_na=False)
    return {
        str(row.file): f"Failure: {failures.caption(row)}"
        for row in table.itertuples(index=False)
        if str(row.file) and str(row.reproduced).lower() == "true"
    }


def failures_note(folder: Path) -> dict[str, Any] | None:
    """How the gallery's episodes were chosen, and the chosen ones a replay did not reproduce (not drawn)."""
    path = folder / failures.FAILURES_CSV
    if not path.is_file():
        return None
    table = pd.read_csv(path, keep_default_na=False)
    missed = [row for row in table.itertuples(index=False) if str(row.reproduced).lower() != "true"]
    return {
        "rule": failures.RULE,
        "chosen": len(table),
        "drawn": len(table) - len(missed),
        "missed": [
            f"{failures.caption(row)}: the replay gave {row.replayed_outcome} after {row.replayed_steps} steps"
            for row in missed
        ],
    }


def notes_section(folder: Path, members: list[StudyInfo], results: Path) -> list[dict[str, Any]]:
    """Every other Markdown file of the folder (tables, notes), rendered, with a study's ``compare`` file too."""
    paths = [p for p in sorted(folder.glob("*.md")) if p.name != "claims.md"]
    for study in members:
        if study.compare and (results / study.compare["file"]).is_file():
            paths.append(results / study.compare["file"])
    first = {"table1.md": 0, "learning.md": 1, "behaviour.md": 2, "detection.md": 3, "README.md": 8, "PLAN.md": 9}
    paths.sort(key=lambda p: (first.get(p.name, 5), p.name))
    return [
        {"file": p.relative_to(results).as_posix(), "html": markdown(p.read_text()), "open": first.get(p.name, 5) < 5}
        for p in dict.fromkeys(paths)
    ]


def _config_defaults(conf: Path) -> dict[str, str]:
    data = yaml.safe_load((conf / "config.yaml").read_text()) or {}
    defaults = {}
    for entry in data.get("defaults", []):
        if isinstance(entry, dict):
            defaults.update({str(k): str(v) for k, v in entry.items()})
    return defaults


def settings_section(members: list[StudyInfo], conf: Path = CONF_DIR) -> list[dict[str, Any]]:
    """Per study: the sweep's overrides and the paper budget's, each config-group choice marked as the default or
    shown with its file (what a choice such as ``+setting=chosen`` or ``mpc=gentle`` sets)."""
    defaults = _config_defaults(conf)
    studies = []
    for study in members:
        overrides, files = [], {}
        for override in (*study.sweep, *study.budget.get("paper", ())):
            key, _, value = override.lstrip("+").partition("=")
            options = [v.strip() for v in value.split(",")] if (conf / key).is_dir() else []
            default = bool(options) and options == [defaults.get(key)]
            overrides.append({"text": override, "default": default})
            for option in options:
                path = conf / key / f"{option}.yaml"
                if path.is_file() and option != defaults.get(key):
                    files[f"conf/{key}/{option}.yaml"] = path.read_text()
        studies.append({"study": study, "overrides": overrides, "files": files})
    return studies


def _figure(value: Any) -> str:
    """A benchmark's figure: thousands separated from 10,000 up, else 4 significant digits."""
    if isinstance(value, int | float) and not isinstance(value, bool) and abs(value) >= 1e4:
        return f"{value:,.0f}"
    return _number(value, 4)


def _target_rows(data: dict[str, Any]) -> list[list[str]]:
    """Each measure a benchmark gives a target for: measured, target, their ratio, and whether it meets it."""
    rows = []
    for key, target in (data.get("targets") or {}).items():
        measured = data.get(key)
        if isinstance(measured, int | float) and target:
            lower = key.endswith(("_ms", "_s")) and "_per_" not in key  # a time: lower is better
            meets = measured <= target if lower else measured >= target
            rows.append([key, _figure(measured), _figure(target), f"{measured / target:.3g}", "yes" if meets else "no"])
    return rows


def benchmarks_section(results: Path) -> list[dict[str, Any]]:
    """Each speed benchmark of ``results/benchmarks/``: measured against target (and their ratio) where the file
    gives targets, else its top-level figures (a table of them for a file of labelled runs)."""
    found = []
    for path in sorted((results / "benchmarks").glob("*.json")):
        data = json.loads(path.read_text())
        rows = _target_rows(data)
        labelled = {k: v for k, v in data.items() if isinstance(v, dict) and k not in ("machine", "targets", "sizes")}
        scalars = {k: v for k, v in data.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        if rows:
            columns = ["measure", "measured", "target", "measured / target", "meets target"]
        elif labelled and not scalars:
            keys = [k for k in BENCHMARK_FIGURES if any(k in v for v in labelled.values())]
            columns, rows = (
                ["label", *keys],
                [[label, *(_figure(v.get(k)) for k in keys)] for label, v in labelled.items()],
            )
        else:
            columns, rows = ["measure", "value"], [[k, _figure(v)] for k, v in scalars.items()]
        found.append({"file": path.name, "columns": columns, "rows": rows})
    return found


def reader_views() -> dict[str, dict[str, Any]]:
    """:data:`READER_VIEWS` as the saved views :func:`pipelines.running.tracking.save_views` stores: each a filter
    on the run kind, newest first, and its columns as MLflow's runs table names them."""
    views = {}
    for key, (name, kind, tags, metrics) in READER_VIEWS.items():
        columns = [f"tags.`{t.removeprefix('tags.')}`" for t in tags] + [f"metrics.`{m}`" for m in metrics]
        state = {
            "searchFilter": f"tags.kind = '{kind}'",
            "orderByKey": "attributes.start_time",
            "orderByAsc": False,
            "selectedColumns": ["attributes.`Source`", *columns],
        }
        views[key] = {"name": name, "state": state}
    return views


def mlflow_section(members: list[StudyInfo]) -> dict[str, Any]:
    """Where the folder's runs are in MLflow (the experiments, their description, the saved views)."""
    experiments = list(dict.fromkeys(s.experiment for s in members))
    return {"experiments": experiments, "views": READER_VIEWS, "commands": all(s.command for s in members)}


# --- pages --------------------------------------------------------------------------------------------------------


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        undefined=jinja2.StrictUndefined,
    )
    env.filters["inline"] = inline
    env.globals["static"] = {name: (TEMPLATES / name).read_text() for name in ("report.css", "report.js")}
    return env


def study_page(results: Path, name: str, members: list[StudyInfo], conf: Path = CONF_DIR) -> str:
    """The HTML of the page of study folder ``name`` (relative to ``results``) and its studies."""
    folder = results / name
    claims = folder / "claims.md"
    prov = provenance(folder, results, members)
    context = {
        "title": folder_title(name, members),
        "folder": name,
        "members": members,
        "provenance": prov,
        "claims": markdown(claims.read_text()) if claims.is_file() else None,
        "verdicts": verdicts(claims.read_text()) if claims.is_file() else None,
        "table1": table1_section(folder),
        "table1_md": (folder / "table1.md").is_file(),
        "per_seed": per_seed_section(folder, members),
        "figures": figures_section(folder),
        "failures": failures_note(folder),
        "notes": notes_section(folder, members, results),
        "settings": settings_section(members, conf),
        "mlflow": mlflow_section(members),
        "index": "index.html" if name == "." else "../" * len(Path(name).parts) + "index.html",
    }
    return _environment().get_template("study.html.j2").render(**context)


def index_page(results: Path, folders: dict[str, list[StudyInfo]]) -> str:
    """The HTML of the index: every study folder's page (a relative link), its studies and verdicts; the benchmarks."""
    entries = []
    for name, members in folders.items():
        claims, page = results / name / "claims.md", results / name / REPORT
        entries.append(
            {
                "size": f"{page.stat().st_size / 1e6:.2f} MB" if page.is_file() else "",
                "title": folder_title(name, members),
                "href": REPORT if name == "." else f"{name}/{REPORT}",
                "members": members,
                "verdicts": verdicts(claims.read_text()) if claims.is_file() else None,
            }
        )
    context = {"title": "safenav results", "entries": entries, "benchmarks": benchmarks_section(results)}
    return _environment().get_template("index.html.j2").render(**context)


def write_study(results: Path, name: str, members: list[StudyInfo], conf: Path = CONF_DIR) -> Path:
    """Write ``results/<name>/report.html``; return its path."""
    path = results / name / REPORT
    path.write_text(study_page(results, name, members, conf))
    return path


def write_all(results: Path, conf: Path = CONF_DIR) -> list[Path]:
    """Every study folder's page of ``results`` and the index; the paths written (the index last)."""
    folders = study_folders(results, all_studies(conf))
    pages = [write_study(results, name, members, conf) for name, members in folders.items()]
    index = results / INDEX
    index.write_text(index_page(results, folders))
    return [*pages, index]


# --- MLflow -------------------------------------------------------------------------------------------------------


def experiment_note(members: list[StudyInfo], budget: str, seeds: dict[str, int] | None = None) -> str:
    """An experiment's description (Markdown): each study of it, what it is, its budget's overrides and seeds."""
    lines = []
    for study in members:
        n = (seeds or {}).get(study.name, study.seeds.get(budget))
        span = f"seeds {study.seed_start}-{study.seed_start + n - 1}" if isinstance(n, int) else "seeds not stated"
        where = "results/" if study.folder == "." else f"results/{study.folder}/"
        lines += [
            f"**Study `{study.name}`** ({study.role}; `{study.file}`): {study.description}",
            "",
            f"- budget `{budget}`: `{' '.join(study.budget.get(budget, ()))}`; {n} {span}",
            f"- sweep: `{' '.join(study.sweep)}`",
            f"- published to `{where}` (its page: `{where}{REPORT}`, also an artifact of the parent run)",
            "",
        ]
    views = ", ".join(f"'{name}'" for name, *_ in READER_VIEWS.values())
    lines.append(f"Saved views of the runs table (the views menu): {views}.")
    return "\n".join(lines).strip() + "\n"


def experiment_tags(members: list[StudyInfo], budget: str) -> dict[str, str]:
    folders = dict.fromkeys("results/" if s.folder == "." else f"results/{s.folder}/" for s in members)
    return {
        "safenav.studies": ",".join(s.name for s in members),
        "safenav.roles": ",".join(dict.fromkeys(s.role for s in members)),
        "safenav.budget": budget,
        "safenav.results": ",".join(folders),
        "mlflow.experimentKind": "custom_model_development",  # the UI opens it as model training, not GenAI
    }


def _experiment_for(study: StudyInfo, budget: str) -> str:
    """The study's MLflow experiment at ``budget`` (as pipelines.reproduce names it: suffixed below the paper's)."""
    return study.experiment if budget == "paper" else f"{study.experiment}_{budget}"


def parent_run_name(study: str, budget: str, seeds: int | None) -> str:
    """A study's parent run name as a sentence, e.g. ``table1 · paper budget · 20 seeds``."""
    return f"{study} · {budget} budget" + ("" if seeds is None else f" · {seeds} seeds")


def publish(
    client, experiment_id: str, parent_run_id: str, study: str, results: Path, budget: str, seeds: dict[str, int]
) -> list[str]:
    """A study on MLflow, once its folder's page is written: its parent run named and carrying the folder's files
    (page, tables, claims, figures, runs.csv) as artifacts, its experiment described and tagged (all the studies
    that share it) with the reader's saved views. Returns the artifact paths logged."""
    studies = load_studies()
    info = studies[study]
    experiment = client.get_experiment(experiment_id).name
    sharing = [s for s in studies.values() if experiment == _experiment_for(s, budget)]
    tracking.rename_run(client, parent_run_id, parent_run_name(study, budget, seeds.get(study)))
    tracking.describe_experiment(
        client, experiment_id, experiment_note(sharing, budget, seeds), experiment_tags(sharing, budget)
    )
    tracking.save_views(client, experiment_id, reader_views())
    # the index's links are to sibling files, which MLflow's artifact view cannot follow
    return tracking.log_study_artifacts(client, parent_run_id, results / info.folder, results, exclude=(INDEX,))
