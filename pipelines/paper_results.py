"""The paper's Table 1, the collision comparison and the claims list, from tracked evaluation runs.

``build(runs, local_minima, novelty_1d, out)`` writes into ``out``:

- ``table1.csv``, ``table1.md``, ``table1.tex``: per scenario, the aware model's
  per-step sum over primitives of Var(P_coll) (mean and standard deviation over
  seeds, 95 % CI) beside the paper's value;
- ``collisions.png``: collision rate per scenario, aware vs unaware, 95 % CIs
  over seeds, and time to goal;
- ``claims.md``: each claim on one line with the paper's figure, ours, and PASS
  or FAIL by the rule stated on the line. A FAIL is reported as it is.

``runs`` is the table of :func:`pipelines.aggregate.load_runs` (one row per
evaluation run); ``local_minima`` and ``novelty_1d`` are the JSON reports of
those studies (or None when they were not run).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: Lütjens et al. (2019), Table 1: E(Var(P_coll)), mean (std) over 20 sessions.
PAPER_TABLE1 = {
    "train": (0.363, 0.0330),
    "noise": (0.820, 0.0915),
    "dropped": (1.93, 0.134),
    "mask_vel": (1.37, 0.0693),
    "mask_pos": (2.41, 0.0643),
}
SCENARIO_NAMES = {"train": "Training", "noise": "Added noise", "dropped": "Dropped observations",
                  "mask_vel": "Masked vel. info.", "mask_pos": "Masked pos. info."}  # fmt: skip
NOVEL = ("noise", "dropped", "mask_vel", "mask_pos")


def mean_ci(values) -> tuple[float, float, float, int]:
    """Mean, standard deviation, 95 % CI half-width (normal approximation) and count."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return math.nan, math.nan, math.nan, 0
    std = float(v.std(ddof=1)) if len(v) > 1 else math.nan
    ci = 1.96 * std / math.sqrt(len(v)) if len(v) > 1 else math.nan
    return float(v.mean()), std, ci, len(v)


def table1(runs):
    import pandas as pd

    rows = []
    aware = runs[runs["model"] == "aware"]
    for scenario, (paper_mean, paper_std) in PAPER_TABLE1.items():
        mean, std, ci, n = mean_ci(aware.loc[aware["scenario"] == scenario, "uncertainty_sum_var"])
        rows.append({"scenario": scenario, "name": SCENARIO_NAMES[scenario], "ours_mean": mean, "ours_std": std,
                     "ours_ci95": ci, "seeds": n, "paper_mean": paper_mean, "paper_std": paper_std,
                     "ratio_to_training_ours": math.nan, "ratio_to_training_paper": paper_mean / PAPER_TABLE1["train"][0]})  # fmt: skip
    table = pd.DataFrame(rows)
    train_mean = float(table.loc[table["scenario"] == "train", "ours_mean"].iloc[0])
    table["ratio_to_training_ours"] = table["ours_mean"] / train_mean if train_mean > 0 else math.nan
    return table


def _fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def write_table1(table, out: Path) -> None:
    table.to_csv(out / "table1.csv", index=False)
    lines = ["| | " + " | ".join(table["name"]) + " |", "|---|" + "---|" * len(table)]
    lines.append("| ours: E(Var(P_coll)) mean (std) | " + " | ".join(
        f"{_fmt(r.ours_mean)} ({_fmt(r.ours_std, 2)})" for r in table.itertuples()) + " |")  # fmt: skip
    lines.append("| ours: 95 % CI | " + " | ".join(f"± {_fmt(r.ours_ci95, 2)}" for r in table.itertuples()) + " |")
    lines.append(
        "| paper (Table 1) | " + " | ".join(f"{r.paper_mean:g} ({r.paper_std:g})" for r in table.itertuples()) + " |"
    )
    lines.append(
        "| ours / ours training | " + " | ".join(_fmt(r.ratio_to_training_ours) for r in table.itertuples()) + " |"
    )
    lines.append(
        "| paper / paper training | "
        + " | ".join(f"{r.ratio_to_training_paper:.2f}" for r in table.itertuples())
        + " |"
    )
    seeds = int(table["seeds"].min())
    (out / "table1.md").write_text(
        f"Per-step sum over the 11 primitives of Var(P_coll), aware model, mean (std) over {seeds} seeds.\n\n"
        + "\n".join(lines) + "\n"
    )  # fmt: skip
    tex = ["\\begin{tabular}{l" + "c" * len(table) + "}", "\\hline",
           " & " + " & ".join(table["name"]) + " \\\\ \\hline",
           "Ours & " + " & ".join(f"{_fmt(r.ours_mean)} ({_fmt(r.ours_std, 2)})" for r in table.itertuples()) + " \\\\",
           "Paper & " + " & ".join(f"{r.paper_mean:g} ({r.paper_std:g})" for r in table.itertuples()) + " \\\\ \\hline",
           "\\end{tabular}"]  # fmt: skip
    (out / "table1.tex").write_text("\n".join(tex) + "\n")


def plot_collisions(runs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    order = list(PAPER_TABLE1)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    sns.barplot(data=runs, x="scenario", y="collision_rate", hue="model", order=order, errorbar=("ci", 95), ax=axes[0])
    axes[0].set_ylabel("collision rate (fraction of episodes)")
    axes[0].set_title("Collisions per scenario (mean over seeds, 95 % CI)")
    sns.barplot(data=runs, x="scenario", y="time_to_goal", hue="model", order=order, errorbar=("ci", 95), ax=axes[1])
    axes[1].set_ylabel("time to goal (s, successful episodes)")
    axes[1].set_title("Time to goal")
    for ax in axes:
        ax.set_xlabel("test scenario")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def claims(runs, table, local_minima: dict | None, novelty_1d: dict | None) -> list[str]:
    """One line per claim: claim | paper | ours | PASS/FAIL (rule)."""
    lines = []

    def verdict(ok: bool | None) -> str:
        return "n/a" if ok is None else ("PASS" if ok else "FAIL")

    t = {r.scenario: r for r in table.itertuples()}
    train = t["train"]
    for s in NOVEL:
        r = t[s]
        ok = None if math.isnan(r.ours_ci95) else (r.ours_mean - r.ours_ci95 > train.ours_mean + train.ours_ci95)
        lines.append(f"| {SCENARIO_NAMES[s]} raises uncertainty over training | {r.paper_mean:g} vs 0.363 | "
                     f"{_fmt(r.ours_mean)} ± {_fmt(r.ours_ci95, 2)} vs {_fmt(train.ours_mean)} ± {_fmt(train.ours_ci95, 2)} | "
                     f"{verdict(ok)} (95 % CIs disjoint, novel above) |")  # fmt: skip
    paper_order = sorted(NOVEL, key=lambda s: PAPER_TABLE1[s][0])
    ours_order = sorted(NOVEL, key=lambda s: t[s].ours_mean)
    lines.append(f"| Ordering of the novel scenarios by uncertainty | {' < '.join(paper_order)} | "
                 f"{' < '.join(ours_order)} | {verdict(ours_order == paper_order)} (same order) |")  # fmt: skip
    for s in ("noise", "mask_pos", "mask_vel", "train", "dropped"):
        stats = {}
        for model in ("aware", "unaware"):
            sel = runs[(runs["model"] == model) & (runs["scenario"] == s)]
            stats[model] = mean_ci(sel["collision_rate"])
        (am, _, aci, an), (um, _, uci, un) = stats["aware"], stats["unaware"]
        ours = f"aware {_fmt(am)} ± {_fmt(aci, 2)} vs unaware {_fmt(um)} ± {_fmt(uci, 2)}"
        if s in ("noise", "mask_pos", "mask_vel"):
            ok = None if an < 2 or un < 2 else am + aci < um - uci
            lines.append(f"| Aware collides less than unaware under {SCENARIO_NAMES[s].lower()} | fewer (Fig. 5) | "
                         f"{ours} | {verdict(ok)} (95 % CIs disjoint, aware below) |")  # fmt: skip
        else:
            ok = None if an < 2 or un < 2 else abs(am - um) <= max(aci, uci)
            lines.append(f"| Aware and unaware collide similarly on {SCENARIO_NAMES[s].lower()} | similar (Fig. 5) | "
                         f"{ours} | {verdict(ok)} (means within one CI half-width) |")  # fmt: skip
    sel = runs[runs["scenario"] == "dropped"]
    at = mean_ci(sel.loc[sel["model"] == "aware", "time_to_goal"])
    ut = mean_ci(sel.loc[sel["model"] == "unaware", "time_to_goal"])
    ok = None if at[3] < 2 or ut[3] < 2 else ut[0] > at[0]
    lines.append(f"| With dropped observations the unaware agent takes longer to reach the goal | longer (text) | "
                 f"aware {_fmt(at[0])} s vs unaware {_fmt(ut[0])} s | {verdict(ok)} (unaware mean above aware) |")  # fmt: skip
    if local_minima is not None:
        s = local_minima["summary"]
        c, i = s["challenging/constant"], s["challenging/increasing"]
        ok = i["final_collision_rate_mean"] + i["final_collision_rate_ci95"] < (
            c["final_collision_rate_mean"] - c["final_collision_rate_ci95"])  # fmt: skip
        lines.append(f"| Challenging case: increasing lambda_v ends with fewer collisions than constant | ~80 % vs lower (Fig. 6) | "
                     f"constant {_fmt(c['final_collision_rate_mean'])} ± {_fmt(c['final_collision_rate_ci95'], 2)} vs "
                     f"increasing {_fmt(i['final_collision_rate_mean'])} ± {_fmt(i['final_collision_rate_ci95'], 2)} | "
                     f"{verdict(ok)} (95 % CIs disjoint, increasing below) |")  # fmt: skip
        e1, e2 = s["easy/constant"], s["easy/increasing"]
        ok = max(e1["final_collision_rate_mean"], e2["final_collision_rate_mean"]) < 0.05
        lines.append(f"| Easy case: both schedules end near zero collisions | near zero (Fig. 6) | "
                     f"constant {_fmt(e1['final_collision_rate_mean'])}, increasing {_fmt(e2['final_collision_rate_mean'])} | "
                     f"{verdict(ok)} (both final means < 5 %) |")  # fmt: skip
    if novelty_1d is not None:
        right, left = novelty_1d["right (training side)"], novelty_1d["left (novel side)"]
        ok = left["mean_variance"] > 2 * right["mean_variance"]
        lines.append(f"| 1-D: novel obstacles get higher uncertainty | higher (Fig. 2) | {_fmt(left['mean_variance'])} vs "
                     f"{_fmt(right['mean_variance'])} | {verdict(ok)} (novel mean variance > 2x training) |")  # fmt: skip
        ok = left["accuracy"] < right["accuracy"] - 0.05
        lines.append(f"| 1-D: the network fails to generalise to novel obstacles | fails (Fig. 2) | accuracy "
                     f"{_fmt(left['accuracy'])} vs {_fmt(right['accuracy'])} | {verdict(ok)} (novel accuracy 5 points lower) |")  # fmt: skip
    return lines


def build(runs, local_minima: dict | None, novelty_1d: dict | None, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    table = table1(runs)
    write_table1(table, out)
    plot_collisions(runs, out / "collisions.png")
    header = ["| claim | paper | ours (mean ± 95 % CI) | verdict (rule) |", "|---|---|---|---|"]
    (out / "claims.md").write_text("\n".join(header + claims(runs, table, local_minima, novelty_1d)) + "\n")
