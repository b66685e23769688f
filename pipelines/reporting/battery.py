"""The battery's tables and figures, read back from a study's FINISHED ``battery`` runs (:mod:`pipelines.kinds.battery`).

Every number is a mean over seeds with its 95 % CI (normal approximation,
:func:`pipelines.reporting.claims.mean_ci`), per setting, model, condition and level:

- ``<study>.md`` / ``<study>.csv``: AUROC, AUPR and FPR95 (novel = positive; the chance AUPR is 0.5,
  clean and novel steps being equally many) of the summed variance and of the kNN detector
  (k = :data:`CHOSEN_K`), the AUROC of each detector (the estimator's parts, every k), the mean
  score over clean (the variance ratio on fixed states), and the calibration of P_coll
  (ECE over 15 bins, Brier, NLL) in distribution and under each level;
- the monotonicity of each detector's AUROC (and of the variance ratio) across a condition's levels:
  Spearman's rho per seed, averaged, with a bootstrap CI over seeds (:func:`safenav.battery.monotonicity`);
- ``<study>_on_policy.csv`` (:func:`paired_on_policy`): per clean, shift and corruption level, each model's collision
  and goal rates on policy, their per-seed difference aware - unaware with a bootstrap CI and a sign-flip
  p-value, and the on-policy variance ratio;
- ``<study>_runs.csv``: one row per (run, condition, level, detector), naming its MLflow run;
- ``<study>_severity.png`` (variance ratio and AUROC against severity, the corruptions),
  ``<study>_shifts.png`` (the same for the shifts), ``<study>_on_policy.png`` (collisions on policy per
  level, both models), ``<study>_roc.png`` (ROC curves at the paper's level of each condition, TPR averaged over
  seeds on a grid of FPR) and ``<study>_reliability.png`` (reliability diagrams, bins pooled over seeds).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from pipelines.reporting.aggregate import finished_runs
from pipelines.reporting.claims import format_mean_ci as fmt
from pipelines.reporting.claims import mean_ci

#: The k of the kNN detector the tables report (the job scores every k of pipelines.kinds.battery.KNN_KS):
#: chosen on the tuning seeds 100-102 at the quick budget (conf/studies/battery.yaml gives the numbers).
CHOSEN_K = 1
ARTIFACTS = ("battery.csv", "roc.csv", "reliability.csv")
#: The columns of the job's on-policy rows (``detector == "on_policy"``) besides ``ratio``.
ON_POLICY = ("collision", "goal", "timeout", "spread_ratio")
#: Conditions whose levels have no order (monotonicity is not computed for them).
CATEGORICAL = ("behaviour",)


def load(plan, tracking_uri: str, experiment: str) -> dict[str, pd.DataFrame]:
    """Each artifact of :data:`ARTIFACTS` of every battery job of ``plan``, concatenated, with the run's setting,
    model, seed and run id; RuntimeError naming the first job without a FINISHED run."""
    import mlflow.artifacts  # deferred: mlflow takes about a second to import

    specs = {spec.key: spec for spec in plan.of("battery")}
    if not specs:
        raise ValueError("the plan has no battery jobs: sweep it with kinds=[battery]")
    runs = {
        r.data.tags["config_hash"]: r.info.run_id
        for r in finished_runs(tracking_uri, experiment, "battery", set(specs))
    }
    frames: dict[str, list[pd.DataFrame]] = {name: [] for name in ARTIFACTS}
    with tempfile.TemporaryDirectory() as folder:
        for key, spec in specs.items():
            if key not in runs:
                raise RuntimeError(f"no FINISHED battery run for {spec.label}: run the study first")
            for name in ARTIFACTS:
                path = mlflow.artifacts.download_artifacts(
                    run_id=runs[key],
                    artifact_path=name,
                    dst_path=str(Path(folder, runs[key])),
                    tracking_uri=tracking_uri,
                )
                table = pd.read_csv(path)
                ids = {
                    "setting": str(spec.resolved.get("setting_name", "default")),
                    "model": spec.job.model,
                    "seed": spec.job.seed,
                    "run_id": runs[key],
                }
                for column, value in reversed(ids.items()):
                    table.insert(0, column, value)
                frames[name].append(table)
    return {name.removesuffix(".csv"): pd.concat(parts, ignore_index=True) for name, parts in frames.items()}


def _stats(values) -> tuple[float, float, float, int]:
    return mean_ci(pd.to_numeric(values, errors="coerce"))


def summarize(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (setting, model, condition, level, detector): mean and CI half-width of each metric over seeds."""
    from safenav.battery import BATTERY, SHIFTS

    out = []
    groups = ["setting", "model", "condition", "level_index", "level", "detector"]
    for key, group in rows.groupby(groups, sort=False):
        entry = dict(zip(groups, key, strict=True))
        level = entry["level"]
        levels = BATTERY.get(entry["condition"], ()) + SHIFTS.get(entry["condition"], ())
        entry["values"] = next((lv.values for lv in levels if lv.name == level), "")
        for metric in ("auroc", "aupr", "fpr95", "ratio", "ece", "brier", "nll", *ON_POLICY):
            if metric in group and group[metric].notna().any():
                mean, _, ci, n = _stats(group[metric])
                entry[metric], entry[f"{metric}_ci95"], entry["seeds"] = mean, ci, n
        out.append(entry)
    return pd.DataFrame(out)


def monotonic(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (setting, model, condition, detector, metric): Spearman's rho of the level index against the metric."""
    from safenav.battery import monotonicity

    out = []
    novel = rows[(rows["level"] != "clean") & ~rows["condition"].isin(CATEGORICAL) & (rows["detector"] != "on_policy")]
    for (setting, model, condition, detector), group in novel.groupby(["setting", "model", "condition", "detector"]):
        for metric in ("auroc", "ratio"):
            if metric not in group or group[metric].isna().all():
                continue
            table = group.pivot_table(index="seed", columns="level_index", values=metric)  # (seeds, levels)
            rho, low, high = monotonicity(table.to_numpy(), np.random.default_rng(0))
            out.append(
                {
                    "setting": setting,
                    "model": model,
                    "condition": condition,
                    "detector": detector,
                    "metric": metric,
                    "rho": rho,
                    "low": low,
                    "high": high,
                    "seeds": len(table),
                }
            )
    return pd.DataFrame(out)


def paired_on_policy(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (setting, condition, level): the aware and unaware models' collision and goal rates and their
    difference aware - unaware per seed (the same evaluation episodes: both models' jobs roll out from the
    same seeds), its mean, bootstrap 95 % CI (BCa) and the two-sided sign-flip p-value; and each model's
    on-policy variance ratio to its clean episodes. Empty without both models."""
    from pipelines.reporting.statistics import bootstrap_ci, sign_flip_test

    picked = rows[rows["detector"] == "on_policy"]
    if not {"aware", "unaware"} <= set(picked["model"]):
        return pd.DataFrame()
    out = []
    keys = ["setting", "condition", "level_index", "level"]
    for key, group in picked.groupby(keys, sort=False):
        entry = dict(zip(keys, key, strict=True))
        for metric in ("collision", "goal"):
            table = group.pivot_table(index="seed", columns="model", values=metric)
            if not {"aware", "unaware"} <= set(table.columns):
                continue
            both = table[["aware", "unaware"]].dropna()
            diffs = (both["aware"] - both["unaware"]).to_numpy()
            entry[f"{metric}_aware"], entry[f"{metric}_unaware"] = both["aware"].mean(), both["unaware"].mean()
            entry[f"{metric}_diff"] = float(diffs.mean()) if len(diffs) else math.nan
            low, high = bootstrap_ci(diffs) if len(diffs) > 1 else (math.nan, math.nan)
            entry[f"{metric}_low"], entry[f"{metric}_high"] = low, high
            entry[f"{metric}_p"] = sign_flip_test(diffs, "two-sided") if len(diffs) > 1 else math.nan
            entry["seeds"] = len(diffs)
        for model in ("aware", "unaware"):
            entry[f"var_ratio_{model}"] = group.loc[group["model"] == model, "ratio"].mean()
        out.append(entry)
    return pd.DataFrame(out)


def _paired_lines(paired: pd.DataFrame, setting: str) -> list[str]:
    if len(paired) == 0:
        return []
    picked = paired[paired["setting"] == setting]
    lines = [
        "",
        f"## Setting `{setting}`: on policy, aware against unaware (paired by seed)",
        "",
        "Each level's episodes driven by each model from the same seeds (the clean row: the evaluation "
        "episodes; a corruption level: the same seeds, observed through it, on that share of the steps for a "
        "partial mask; a shift: the same seeds in the shifted environment). Rates over seeds; the difference "
        "aware - unaware per seed, its mean with a BCa bootstrap 95 % CI and the two-sided sign-flip p-value "
        "(per level, uncorrected: exploratory, the battery gives no verdict). "
        "var ratio: the mean summed variance at the agent's decisions over its clean episodes'.",
        "",
        "| condition | level | collisions aware | unaware | aware - unaware [95 % CI] | p | goals aware | unaware "
        "| aware - unaware [95 % CI] | p | var ratio aware | unaware |",
        "|---" * 12 + "|",
    ]

    def num(value, digits=2):
        return "n/a" if pd.isna(value) else f"{value:.{digits}f}"

    for _, r in picked.iterrows():
        cells = []
        for metric in ("collision", "goal"):
            diff = f"{num(r.get(f'{metric}_diff'))} [{num(r.get(f'{metric}_low'))}, {num(r.get(f'{metric}_high'))}]"
            cells += [
                num(r.get(f"{metric}_aware")),
                num(r.get(f"{metric}_unaware")),
                diff,
                num(r.get(f"{metric}_p"), 3),
            ]
        cells += [num(r.get("var_ratio_aware")), num(r.get("var_ratio_unaware"))]
        lines.append(f"| {r['condition']} | {r['level']} | " + " | ".join(cells) + " |")
    return lines


def _cell(summary_row, metric: str) -> str:
    if summary_row is None or metric not in summary_row or pd.isna(summary_row[metric]):
        return "n/a"
    ci = summary_row.get(f"{metric}_ci95", math.nan)
    return fmt((summary_row[metric], math.nan, ci if not pd.isna(ci) else math.nan, 0))


def write_markdown(
    summary: pd.DataFrame, mono: pd.DataFrame, title: str, path: Path, paired: pd.DataFrame | None = None
) -> None:
    """The Markdown tables of :func:`summarize` and :func:`monotonic`, a section per setting and model, and
    those of :func:`paired_on_policy` per setting."""
    knn = f"knn_k{CHOSEN_K}"
    lines = [
        f"# {title}",
        "",
        "Means ± 95 % CI over seeds (normal approximation). Fixed states: each session's clean evaluation "
        "episodes, observed again through every level with the same dropout masks (novel = positive class; "
        "chance: AUROC 0.5, AUPR 0.5, FPR95 0.95). `var`: summed variance of all members x dropout samples "
        "(the MPC's); `var_ensemble`: members only, dropout off; `var_dropout`: one member's dropout samples; "
        f"`knn_k<k>`: distance to the k-th nearest clean reference window (the tables' k = {CHOSEN_K}). "
        "`values`: whether the values a level writes are held by the training data (module docstring of "
        "`safenav/battery.py`). Calibration: P_coll of the primitive taken against the session's training label.",
        "",
        "Shifts (`ped_speed`, `ped_radius`, `turn`, `speed_change`, `head_on`, `behaviour`: "
        "`safenav.battery.SHIFTS`) are other states, not a corruption of the same ones: each level's "
        "episodes are driven in the shifted environment from the evaluation seeds, and its positives are "
        "their steps (from the change on, for a mid-episode turn or speed change) against the clean "
        "evaluation steps; `values` beyond: outside what the training episodes hold.",
    ]
    paired = pd.DataFrame() if paired is None else paired
    summary = summary[summary["detector"] != "on_policy"]
    for (setting, model), group in summary.groupby(["setting", "model"], sort=False):
        rows = {(r["condition"], r["level"], r["detector"]): r for _, r in group.iterrows()}
        levels = list(dict.fromkeys((r["condition"], r["level"], r["values"]) for _, r in group.iterrows()))
        levels = [lv for lv in levels if lv[0] != "clean"]
        seeds = int(group["seeds"].max())
        lines += [
            "",
            f"## Setting `{setting}`, {model} model ({seeds} seeds)",
            "",
            "### Detection: the summed variance against the kNN detector",
            "",
            "| condition | level | values | var AUROC | var AUPR | var FPR95 | var ratio | "
            f"{knn} AUROC | {knn} AUPR | {knn} FPR95 |",
            "|---" * 10 + "|",
        ]
        for condition, level, values in levels:
            v, k = rows.get((condition, level, "var")), rows.get((condition, level, knn))
            cells = [_cell(v, m) for m in ("auroc", "aupr", "fpr95", "ratio")] + [
                _cell(k, m) for m in ("auroc", "aupr", "fpr95")
            ]
            lines.append(f"| {condition} | {level} | {values} | " + " | ".join(cells) + " |")
        detectors = sorted({d for _, _, d in rows if d not in ("calibration", "var_spread")}, key=_detector_order)
        lines += [
            "",
            "### AUROC of each detector, and the spread of the variance across primitives (ratio to clean)",
            "",
            "| condition | level | " + " | ".join(detectors) + " | var_spread ratio |",
            "|---" * (len(detectors) + 3) + "|",
        ]
        for condition, level, _ in levels:
            cells = [_cell(rows.get((condition, level, d)), "auroc") for d in detectors]
            cells.append(_cell(rows.get((condition, level, "var_spread")), "ratio"))
            lines.append(f"| {condition} | {level} | " + " | ".join(cells) + " |")
        lines += ["", "### Calibration of P_coll", "", "| condition | level | ECE | Brier | NLL |", "|---" * 5 + "|"]
        for condition, level, _ in [("clean", "clean", ""), *levels]:
            r = rows.get((condition, level, "calibration"))
            lines.append(
                f"| {condition} | {level} | " + " | ".join(_cell(r, m) for m in ("ece", "brier", "nll")) + " |"
            )
        picked = mono[(mono["setting"] == setting) & (mono["model"] == model)] if len(mono) else mono
        lines += [
            "",
            "### Does detection follow severity? Spearman's rho of the level index (per seed, averaged) [95 % CI]",
            "",
            "| condition | var AUROC | " + f"{knn} AUROC | var ratio |",
            "|---" * 4 + "|",
        ]
        for condition in dict.fromkeys(c for c, _, _ in levels):
            cells = []
            for detector, metric in (("var", "auroc"), (knn, "auroc"), ("var", "ratio")):
                hit = picked[
                    (picked["condition"] == condition) & (picked["detector"] == detector) & (picked["metric"] == metric)
                ]
                if len(hit) == 0 or pd.isna(hit["rho"].iloc[0]):
                    cells.append("n/a")
                else:
                    r = hit.iloc[0]
                    bounds = "" if pd.isna(r["low"]) else f" [{r['low']:.2f}, {r['high']:.2f}]"
                    cells.append(f"{r['rho']:.2f}{bounds}")
            lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    for setting in dict.fromkeys(summary["setting"]):
        lines += _paired_lines(paired, setting)
    path.write_text("\n".join(lines) + "\n")


def _detector_order(name: str) -> tuple[int, int]:
    order = {"var": 0, "var_ensemble": 1, "var_dropout": 2}
    return (order[name], 0) if name in order else (3, int(name.removeprefix("knn_k")))


def _plt():
    import matplotlib  # deferred: matplotlib loads only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib loads only where a figure is drawn

    return plt


def plot_severity(
    summary: pd.DataFrame, setting: str, path: Path, stamp: str, conditions=None, what: str = "fixed-state"
) -> None:
    """Per condition (of ``conditions``; default all): the summed variance's ratio to clean (top) and AUROC
    (bottom) against the level."""
    plt = _plt()
    picked = summary[(summary["setting"] == setting) & (summary["condition"] != "clean")]
    picked = picked[picked["detector"] != "on_policy"]
    if conditions is not None:
        picked = picked[picked["condition"].isin(list(conditions))]
    conditions = list(dict.fromkeys(picked["condition"]))
    fig, axes = plt.subplots(2, len(conditions), figsize=(2.6 * len(conditions), 5.2), squeeze=False)
    knn = f"knn_k{CHOSEN_K}"
    for col, condition in enumerate(conditions):
        rows = picked[picked["condition"] == condition]
        for model, style in (("aware", "-"), ("unaware", "--")):
            for row, metric, detectors in ((0, "ratio", ("var",)), (1, "auroc", ("var", knn))):
                for detector in detectors:
                    line = rows[(rows["model"] == model) & (rows["detector"] == detector)].sort_values("level_index")
                    if len(line) == 0:
                        continue
                    axes[row, col].errorbar(
                        line["level_index"],
                        line[metric],
                        yerr=line[f"{metric}_ci95"].fillna(0),
                        ls=style,
                        color="C0" if detector == "var" else "C1",
                        marker="o",
                        ms=3,
                        capsize=2,
                        label=f"{detector}, {model}",
                    )
        levels = rows.drop_duplicates("level_index").sort_values("level_index")
        for row in (0, 1):
            axes[row, col].set_xticks(levels["level_index"], levels["level"], rotation=45, fontsize=7)
        axes[0, col].set_title(condition, fontsize=9)
        axes[0, col].axhline(1.0, color="grey", lw=0.8, ls=":")
        axes[1, col].axhline(0.5, color="grey", lw=0.8, ls=":")
        axes[1, col].set_ylim(0, 1)
    axes[0, 0].set_ylabel("summed variance / clean")
    axes[1, 0].set_ylabel("AUROC")
    axes[1, 0].legend(fontsize=6)
    fig.suptitle(f"Battery, setting {setting}: {what} severity response ({stamp})", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_on_policy(summary: pd.DataFrame, setting: str, path: Path, stamp: str) -> None:
    """Collisions on policy per level (the corruptions' levels in the top row, the shifts below), both
    models (means over seeds with 95 % CIs), each model's clean rate dotted."""
    from safenav.battery import BATTERY, SHIFTS

    plt = _plt()
    picked = summary[(summary["setting"] == setting) & (summary["detector"] == "on_policy")]
    panels = [[c for c in group if c in set(picked["condition"])] for group in (BATTERY, SHIFTS)]
    panels = [row for row in panels if row]
    if not panels:
        return
    width = max(len(row) for row in panels)
    fig, axes = plt.subplots(len(panels), width, figsize=(2.4 * width, 2.9 * len(panels)), squeeze=False)
    for ax in axes.flat[:]:
        ax.set_visible(False)
    for ax, condition in [(axes[r, c], name) for r, row in enumerate(panels) for c, name in enumerate(row)]:
        ax.set_visible(True)
        for offset, (model, color) in enumerate((("aware", "C0"), ("unaware", "C3"))):
            line = picked[(picked["condition"] == condition) & (picked["model"] == model)].sort_values("level_index")
            clean = picked[(picked["condition"] == "clean") & (picked["model"] == model)]
            ax.errorbar(
                line["level_index"] + (offset - 0.5) * 0.15,
                line["collision"],
                yerr=line["collision_ci95"].fillna(0),
                color=color,
                marker="o",
                ms=3,
                ls="",
                capsize=2,
                label=model,
            )
            if len(clean):
                ax.axhline(float(clean["collision"].iloc[0]), color=color, lw=0.8, ls=":")
        levels = picked[picked["condition"] == condition].drop_duplicates("level_index").sort_values("level_index")
        ax.set_xticks(levels["level_index"], levels["level"], rotation=45, fontsize=7)
        ax.set_title(condition, fontsize=9)
        ax.set_ylim(0, 1)
    axes[0, 0].set_ylabel("collision rate")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"Battery, setting {setting}: collisions on policy per level, clean dotted ({stamp})", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_roc(roc: pd.DataFrame, setting: str, path: Path, stamp: str) -> None:
    """ROC curves of each detector at the paper's level of every condition (aware model), TPR averaged over seeds."""
    plt = _plt()
    picked = roc[(roc["setting"] == setting) & (roc["model"] == "aware")]
    conditions = list(dict.fromkeys(picked["condition"]))
    fig, axes = plt.subplots(1, len(conditions), figsize=(2.6 * len(conditions), 2.9), squeeze=False)
    for ax, condition in zip(axes[0], conditions, strict=True):
        rows = picked[picked["condition"] == condition]
        for detector in sorted(set(rows["detector"]), key=_detector_order):
            curve = rows[rows["detector"] == detector].groupby("fpr")["tpr"].mean()
            ax.plot(curve.index, curve.to_numpy(), lw=1, label=detector)
        ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
        ax.set_title(f"{condition} {rows['level'].iloc[0]}", fontsize=8)
        ax.set_xlabel("FPR", fontsize=7)
    axes[0, 0].set_ylabel("TPR")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"Battery, setting {setting}, aware model: ROC at the paper's levels ({stamp})", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_reliability(bins: pd.DataFrame, setting: str, path: Path, stamp: str) -> None:
    """Reliability diagrams of P_coll (bins pooled over seeds), clean and at each condition's paper level."""
    plt = _plt()
    picked = bins[bins["setting"] == setting].copy()
    panels = list(dict.fromkeys(zip(picked["condition"], picked["level"], strict=True)))
    fig, axes = plt.subplots(1, len(panels), figsize=(2.4 * len(panels), 2.8), squeeze=False)
    for ax, (condition, level) in zip(axes[0], panels, strict=True):
        rows = picked[(picked["condition"] == condition) & (picked["level"] == level)]
        for model in ("aware", "unaware"):
            m = rows[(rows["model"] == model) & (rows["count"] > 0)]
            if len(m) == 0:
                continue
            pooled = m.assign(p=m["mean_prob"] * m["count"], f=m["frequency"] * m["count"]).groupby("bin")
            sums = pooled[["p", "f", "count"]].sum()
            ax.plot(sums["p"] / sums["count"], sums["f"] / sums["count"], marker="o", ms=3, lw=1, label=model)
        ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_title(f"{condition}" + ("" if level == "clean" else f" {level}"), fontsize=8)
        ax.set_xlabel("mean P_coll", fontsize=7)
    axes[0, 0].set_ylabel("label frequency")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"Battery, setting {setting}: reliability of P_coll ({stamp})", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write(data: dict[str, pd.DataFrame], folder: Path, prefix: str, title: str, stamp: str) -> list[Path]:
    """Every file of the module docstring, ``<prefix>*`` in ``folder``; the paths written."""
    from safenav.battery import BATTERY, SHIFTS

    rows = data["battery"]
    summary, mono, paired = summarize(rows), monotonic(rows), paired_on_policy(rows)
    suffixes = (".md", ".csv", "_monotonicity.csv", "_runs.csv", "_on_policy.csv")
    files = [folder / f"{prefix}{suffix}" for suffix in suffixes]
    write_markdown(summary, mono, title, files[0], paired)
    summary.to_csv(files[1], index=False)
    mono.to_csv(files[2], index=False)
    rows.to_csv(files[3], index=False)
    paired.to_csv(files[4], index=False)
    for setting in dict.fromkeys(summary["setting"]):
        tag = "" if setting == summary["setting"].iloc[0] else f"_{setting}"
        names = ("severity", "shifts", "on_policy", "roc", "reliability")
        figures = dict(zip(names, (folder / f"{prefix}{tag}_{name}.png" for name in names), strict=True))
        plot_severity(summary, setting, figures["severity"], stamp, BATTERY)
        plot_roc(data["roc"], setting, figures["roc"], stamp)
        plot_reliability(data["reliability"], setting, figures["reliability"], stamp)
        drawn = ["severity", "roc", "reliability"]
        if set(SHIFTS) & set(summary.loc[summary["setting"] == setting, "condition"]):
            plot_severity(summary, setting, figures["shifts"], stamp, SHIFTS, "shift")
            plot_on_policy(summary, setting, figures["on_policy"], stamp)
            drawn += ["shifts", "on_policy"]
        files += [figures[name] for name in names if name in drawn]
    return files
