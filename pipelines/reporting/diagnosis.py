"""The diagnosis's tables and figure: one table per hypothesis, read back from its study's MLflow runs.

Each diagnosis study (``conf/studies/diagnosis_*.yaml``) sweeps the cells of one
hypothesis (``conf/setting/*.yaml``, or sizes of ``conf/budget/diag_*.yaml``) over
the tuning seeds, with both models, the five scenarios and fixed-state detection.
For every cell this writes, with means and 95 % CIs over seeds:

- the fixed-state AUROC of the aware model's summed variance, corrupted against
  clean on the same states, per condition (``detect`` runs);
- Table 1's on-policy ratios, the aware model's mean per-step summed variance under
  a condition over that on the training distribution, per seed (``evaluate`` runs);
- collisions and goals of the aware and the unaware model per scenario.

Files: ``<out>/<hypothesis>.{md,csv}``, ``<out>/<hypothesis>_runs.csv`` (one row per
evaluation, with the MLflow runs it comes from) and ``<out>/auroc.png`` (AUROC per
condition for each cell, a panel per hypothesis).
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from pipelines.planning.config import SCENARIOS
from pipelines.reporting.aggregate import finished_runs
from pipelines.reporting.claims import format_mean_ci as _fmt
from pipelines.reporting.claims import mean_ci

#: The corruptions a detection job scores (every corruption scenario but the training one).
NOVEL = tuple(s for s in SCENARIOS if s != "clean")


def load(plan, tracking_uri: str, experiment: str):
    """One row per (cell, model, seed, scenario) of ``plan``, with the metrics of its evaluation and detection."""

    keys = {spec.key for spec in plan.jobs}
    metrics, run_ids = {}, {}
    for kind in ("evaluate", "detect", "session"):
        for run in finished_runs(tracking_uri, experiment, kind, keys):
            metrics[run.data.tags["config_hash"]] = run.data.metrics
            run_ids[run.data.tags["config_hash"]] = run.info.run_id
    rows = []
    for row in plan.rows:
        evaluation, detect, train = (metrics.get(row[k] or "", {}) for k in ("evaluate", "detect", "session"))
        out = {k: row[k] for k in ("setting", "budget", "model", "seed", "scenario")}
        for kind in ("evaluate", "detect"):  # the MLflow runs every number of the row comes from
            out[f"{kind}_run"] = run_ids.get(row[kind] or "", "")
        out["experience_steps"] = train.get("train/experience_steps", math.nan)
        for name in ("collision_rate", "goal_rate", "uncertainty_sum_var"):
            out[name] = evaluation.get(f"eval/{name}", math.nan)
        for name in NOVEL:
            out[f"auroc_{name}"] = detect.get(f"detect/auroc_{name}", math.nan)
            out[f"fixed_ratio_{name}"] = detect.get(f"detect/ratio_{name}", math.nan)
        rows.append(out)
    return pd.DataFrame(rows)


def summarize(rows, by: str):
    """One row per cell: AUROC, fixed-state and on-policy ratios (aware), collisions and goals (both models)."""

    out = []
    for cell, group in rows.groupby(by, sort=False):
        entry: dict = {by: cell}
        aware = group[group["model"] == "aware"]
        clean = aware[aware["scenario"] == "clean"].set_index("seed")
        entry["experience_steps"] = mean_ci(clean["experience_steps"])[0]
        for name in NOVEL:
            entry[f"auroc_{name}"] = mean_ci(clean[f"auroc_{name}"])
            entry[f"fixed_ratio_{name}"] = mean_ci(clean[f"fixed_ratio_{name}"])
            novel = aware[aware["scenario"] == name].set_index("seed")["uncertainty_sum_var"]
            entry[f"ratio_{name}"] = mean_ci((novel / clean["uncertainty_sum_var"]).dropna())
        entry["var_clean"] = mean_ci(clean["uncertainty_sum_var"])
        for model in ("aware", "unaware"):
            sel = group[group["model"] == model]
            for scenario in SCENARIOS:
                picked = sel[sel["scenario"] == scenario]
                entry[f"{model}_collision_{scenario}"] = mean_ci(picked["collision_rate"])
                entry[f"{model}_goal_{scenario}"] = mean_ci(picked["goal_rate"])
        entry["seeds"] = int(clean.index.nunique())
        out.append(entry)
    return pd.DataFrame(out)


def write(summary, by: str, title: str, out: Path) -> None:
    """``<out>.md`` (three tables) and ``<out>.csv`` (means and CI half-widths) of one hypothesis."""

    flat = {}
    for column in summary.columns:
        values = summary[column]
        if isinstance(values.iloc[0], tuple):
            flat[column] = [v[0] for v in values]
            flat[f"{column}_ci95"] = [v[2] for v in values]
        else:
            flat[column] = list(values)
    pd.DataFrame(flat).to_csv(out.with_suffix(".csv"), index=False)
    cells = list(summary[by])
    lines = [
        f"# {title}",
        "",
        "Means ± 95 % CI over seeds (seeds per cell in the last column; the diagnosis studies use tuning seeds "
        "from 100, the Table 1 studies held-out seeds from 0: none of these).",
        "",
        "## Fixed-state AUROC of the summed variance (aware model; corrupted against clean, same states)",
        "",
        f"| {by} | " + " | ".join(NOVEL) + " | seeds |",
        "|---" * (len(NOVEL) + 2) + "|",
    ]
    for i, cell in enumerate(cells):
        r = summary.iloc[i]
        lines.append(f"| {cell} | " + " | ".join(_fmt(r[f"auroc_{n}"]) for n in NOVEL) + f" | {r['seeds']} |")
    lines += [
        "",
        "## Table 1 ratios over training (aware model): on-policy, and on the fixed states",
        "",
        f"| {by} | summed variance, training | " + " | ".join(f"{n} on-policy / fixed" for n in NOVEL) + " |",
        "|---" * (len(NOVEL) + 2) + "|",
    ]
    for i, cell in enumerate(cells):
        r = summary.iloc[i]
        ratios = [f"{_fmt(r[f'ratio_{n}'])} / {_fmt(r[f'fixed_ratio_{n}'])}" for n in NOVEL]
        lines.append(f"| {cell} | {_fmt(r['var_clean'], 4)} | " + " | ".join(ratios) + " |")
    lines += [
        "",
        "## Collisions and goals, aware / unaware",
        "",
        f"| {by} | experience steps | "
        + " | ".join(f"{s}: collisions" for s in SCENARIOS)
        + " | clean: goals | noise: goals |",
        "|---" * (len(SCENARIOS) + 4) + "|",
    ]
    for i, cell in enumerate(cells):
        r = summary.iloc[i]

        def pair(metric: str, scenario: str, row=r) -> str:
            a, u = row[f"aware_{metric}_{scenario}"], row[f"unaware_{metric}_{scenario}"]
            return f"{_fmt(a)} / {_fmt(u)}"

        steps = r["experience_steps"]
        lines.append(
            f"| {cell} | {'n/a' if math.isnan(steps) else f'{steps:,.0f}'} | "
            + " | ".join(pair("collision", s) for s in SCENARIOS)
            + f" | {pair('goal', 'clean')} | {pair('goal', 'noise')} |"
        )
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def plot_auroc(frames: dict[str, tuple[object, str]], path: Path, stamp: str = "") -> None:
    """AUROC per condition for each cell, one panel per hypothesis (bars: mean; lines: seeded bootstrap 95 % CI);
    ``stamp`` (the commit and job code) goes into the figure's title."""
    import matplotlib  # deferred: matplotlib loads only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib loads only where a figure is drawn
    import seaborn as sns  # deferred: seaborn (and matplotlib) load only where a figure is drawn

    fig, axes = plt.subplots(1, len(frames), figsize=(4.2 * len(frames), 3.6), squeeze=False)
    for ax, (name, (rows, by)) in zip(axes[0], frames.items(), strict=True):
        aware = rows[(rows["model"] == "aware") & (rows["scenario"] == "clean")]
        long = pd.DataFrame(
            [
                {by: r[by], "condition": n, "AUROC": r[f"auroc_{n}"], "seed": r["seed"]}
                for _, r in aware.sort_values([by, "seed"]).iterrows()
                for n in NOVEL
            ]
        )
        order = list(dict.fromkeys(rows[by]))
        sns.barplot(
            long,
            x=by,
            y="AUROC",
            hue="condition",
            order=order,
            hue_order=list(NOVEL),
            ax=ax,
            errorbar=("ci", 95),
            seed=0,
        )
        ax.axhline(0.5, color="grey", lw=0.8, ls="--")
        ax.set_ylim(0, 1)
        ax.set_title(name)
        ax.tick_params(axis="x", rotation=40)
        ax.legend(fontsize=7, loc="lower right")
    if stamp:
        fig.suptitle(stamp, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
