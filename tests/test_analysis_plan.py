"""The analysis plan: its checks, the paired statistics it asks for, the ledger and the power rule, and its CLI."""

import copy
import hashlib
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipelines.reporting import analysis_plan as ap
from pipelines.reporting import statistics as st

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "conf" / "analysis_plan.yaml"
SCENARIOS = ("clean", "noise", "dropped", "mask_vel", "mask_pos")


@pytest.fixture(scope="module")
def plan() -> ap.Plan:
    return ap.load_plan(PLAN)


def _row(model, seed, scenario, collision=0.0, ttg=8.0, var=0.01):
    return {
        "run_id": f"{model}-{seed}-{scenario}",
        "model": model,
        "seed": seed,
        "scenario": scenario,
        "collision_rate": collision,
        "goal_rate": 0.9,
        "timeout_rate": 0.1,
        "time_to_goal": ttg,
        "uncertainty_sum_var": var,
    }


def hand_made_runs(seeds: int = 10) -> pd.DataFrame:
    """Runs whose verdicts are known. Seeds differ tenfold in their variance level, so only a paired test
    sees the 1.2x rise under noise; see EXPECTED."""
    rows = []
    for seed in range(seeds):
        level = 0.01 * (1 + seed)
        wobble = 1 + 0.02 * (-1) ** seed
        var = {
            "clean": level,
            "noise": 1.2 * level * wobble,
            "dropped": level * (1 + 0.05 * (-1) ** seed),
            "mask_vel": 0.5 * level,
            "mask_pos": 20 * level,
        }
        aware = {"clean": 0.02, "noise": 0.02, "dropped": 0.0, "mask_vel": 0.2, "mask_pos": 0.1}
        unaware = {"clean": 0.02, "noise": 0.10, "dropped": 0.06, "mask_vel": 0.1, "mask_pos": 0.1}
        for s in SCENARIOS:
            ttg_aware = np.nan if (s == "dropped" and seed == 3) else 8.0
            rows.append(_row("aware", seed, s, aware[s], ttg_aware, var[s]))
            rows.append(_row("unaware", seed, s, unaware[s], 10.0 + 0.1 * seed, 0.0))
    return pd.DataFrame(rows)


#: claim -> (the plan's verdict, the old rule's verdict) on hand_made_runs()
EXPECTED = {
    "rise_noise": ("PASS", "FAIL"),  # 1.2x on every seed: paired, clear; unpaired, the seeds' spread hides it
    "rise_dropped": ("FAIL", "FAIL"),
    "rise_mask_vel": ("FAIL", "FAIL"),
    "rise_mask_pos": ("PASS", "PASS"),
    "ordering": ("FAIL", "FAIL"),  # mask_vel < dropped < noise < mask_pos
    "fewer_noise": ("PASS", "PASS"),
    "fewer_mask_pos": ("FAIL", "FAIL"),
    "fewer_mask_vel": ("FAIL", "FAIL"),
    "similar_clean": ("PASS", "PASS"),
    "similar_dropped": ("FAIL", "FAIL"),  # 0.06 apart, outside the 0.02 margin
    "longer_dropped": ("PASS", "PASS"),
}


# ------------------------------------------------------------------------------------------- the plan


def test_the_committed_plan_loads(plan):
    assert plan.alpha == 0.05 and plan.primary == "sign_flip" and plan.correction == "holm"
    assert plan.held_out == 40 and plan.tuning == (100, 101, 102, 103, 104) and plan.min_seeds == 8
    assert [c.id for c in plan.claims] == list(EXPECTED)
    assert len(plan.members) == 10 and "ordering" not in plan.members
    assert plan.claim("similar_clean").margin == 0.02 and plan.claim("fewer_noise").direction == "less"
    assert plan.level_for(plan.claim("rise_noise")) == pytest.approx(0.005)
    assert plan.level_for(plan.claim("ordering")) == 0.05


def test_plan_hash_is_the_files_sha256(plan, tmp_path):
    assert plan.hash == ap.plan_hash(PLAN) == hashlib.sha256(PLAN.read_bytes()).hexdigest()[:16]
    copy_ = tmp_path / "plan.yaml"
    copy_.write_bytes(PLAN.read_bytes() + b"\n")
    assert len(ap.plan_hash(copy_)) == 16 and ap.plan_hash(copy_) != plan.hash


def _mutated(tmp_path, change) -> Path:
    node = yaml.safe_load(PLAN.read_text())
    change(node)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(node, sort_keys=False))
    return path


def _claim(node, cid):
    return next(c for c in node["claims"] if c["id"] == cid)


BAD = {
    "kind": (
        lambda n: _claim(n, "rise_noise").update(kind="diff"),
        "claim rise_noise.kind: 'diff' is not one of difference, equivalence, ordering",
    ),
    "unknown top-level field": (lambda n: n.update(alpah=0.05), "top level: unknown field 'alpah'"),
    "alpha": (lambda n: n.update(alpha=1.5), r"alpha: must be a number in \(0, 1\)"),
    "metric": (
        lambda n: _claim(n, "fewer_noise").update(metric="collisions"),
        "claim fewer_noise.metric: 'collisions' is not one of collision_rate, goal_rate",
    ),
    "model": (
        lambda n: _claim(n, "fewer_noise")["baseline"].update(model="baseline"),
        "claim fewer_noise.baseline.model: 'baseline' is not one of aware, unaware",
    ),
    "member": (lambda n: n["family"]["members"].append("nope"), "family.members: 'nope' is not a claim id"),
    "ordering in family": (lambda n: n["family"]["members"].append("ordering"), "has no p-value"),
    "margin": (lambda n: _claim(n, "similar_clean").pop("margin"), "claim similar_clean.margin: .*positive margin"),
    "direction on equivalence": (lambda n: _claim(n, "similar_clean").update(direction="less"), "has no direction"),
    "missing direction": (lambda n: _claim(n, "rise_noise").pop("direction"), "missing field 'direction'"),
    "old rule": (
        lambda n: _claim(n, "rise_noise").update(old_rule="means_within_ci"),
        r"does not judge a difference claim \(valid: ci_above, ci_below, mean_greater\)",
    ),
    "tuning overlap": (lambda n: n["seeds"].update(tuning=[100, 3]), "tuning seeds \\[3\\] are among the held-out"),
    "above cap": (lambda n: n["seeds"].update(held_out=50), "seeds.held_out: 50 is above power.cap"),
    "primary test": (
        lambda n: n["tests"].update(primary="wilcoxon"),
        "tests.primary: 'wilcoxon' is not one of sign_flip, t",
    ),
    "resamples": (lambda n: n["bootstrap"].update(n_resamples=0), "bootstrap.n_resamples: must be at least 1"),
    "bool as number": (lambda n: n["ordering"].update(seed=True), "ordering.seed: must be an integer"),
    "duplicate id": (
        lambda n: n["claims"].append(copy.deepcopy(n["claims"][0])),
        "'rise_noise' appears more than once",
    ),
    "source role": (
        lambda n: n["power"]["sources"][0].update(role="main"),
        r"power.sources\[0\].role: 'main' is not one of seed_count, sensitivity",
    ),
}


@pytest.mark.parametrize("case", BAD)
def test_a_bad_field_is_named_with_its_choices(tmp_path, case):
    change, message = BAD[case]
    with pytest.raises(ValueError, match=message) as info:
        ap.load_plan(_mutated(tmp_path, change))
    assert "analysis plan" in str(info.value)


def test_a_file_that_is_no_plan(tmp_path):
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="top level: must be a mapping"):
        ap.load_plan(tmp_path / "list.yaml")
    (tmp_path / "broken.yaml").write_text("alpha: [0.05\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        ap.load_plan(tmp_path / "broken.yaml")


# ---------------------------------------------------------------------------------- paired differences


def test_paired_differences_pair_by_seed_and_name_the_dropped(plan):
    runs = hand_made_runs()
    runs = runs[~((runs["model"] == "unaware") & (runs["scenario"] == "noise") & (runs["seed"] == 4))]
    d = ap.paired_differences(runs.sample(frac=1, random_state=0), plan.claim("fewer_noise"))
    assert list(d.index) == [0, 1, 2, 3, 5, 6, 7, 8, 9] and d.name == "fewer_noise"
    assert d.to_numpy() == pytest.approx(np.full(9, -0.08))
    assert d.attrs["dropped"] == {4: "no unaware/noise run"} and "seed 4 dropped" in d.attrs["note"]
    ratio = ap.paired_differences(runs, plan.claim("rise_mask_pos"))
    assert ratio.to_numpy() == pytest.approx(np.full(10, np.log(20)))
    ttg = ap.paired_differences(runs, plan.claim("longer_dropped"))
    assert 3 not in ttg.index and ttg.attrs["dropped"] == {3: "aware/dropped has no time_to_goal"}
    assert ttg[5] == pytest.approx(10.5 - 8.0)  # unaware - aware


def test_paired_differences_refuse_an_ambiguous_pairing(plan):
    runs = hand_made_runs()
    runs = pd.concat([runs, runs.iloc[[0]]])
    with pytest.raises(ValueError, match="more than one aware/clean run"):
        ap.paired_differences(runs, plan.claim("rise_noise"))
    with pytest.raises(ValueError, match="lacks the column"):
        ap.paired_differences(runs.drop(columns="seed"), plan.claim("rise_noise"))


def test_ordering_table_and_share(plan):
    runs = hand_made_runs()
    claim = plan.claim("ordering")
    table = ap.ordering_table(runs, claim)
    assert list(table.columns) == ["noise", "mask_vel", "dropped", "mask_pos"] and len(table) == 10
    assert table["mask_vel"].to_numpy() == pytest.approx(np.full(10, np.log(0.5)))
    # into the paper's order, noise 1.2x < mask_vel 1.5x < dropped 2x < mask_pos 20x: the ordering passes
    aware = runs["model"] == "aware"
    runs.loc[aware & (runs["scenario"] == "mask_vel"), "uncertainty_sum_var"] *= 3.0
    runs.loc[aware & (runs["scenario"] == "dropped"), "uncertainty_sum_var"] *= 2.0
    ledger = ap.judge(runs, plan).set_index("claim_id")
    assert ledger.loc["ordering", "observed"] == "noise < mask_vel < dropped < mask_pos"
    assert ledger.loc["ordering", "share"] == 1.0 and ledger.loc["ordering", "verdict"] == "PASS"


# ------------------------------------------------------------------------------------------ the ledger


@pytest.fixture(scope="module")
def hand_ledger(plan) -> pd.DataFrame:
    return ap.judge(hand_made_runs(), plan).set_index("claim_id")


@pytest.mark.parametrize("claim_id", EXPECTED)
def test_the_ledger_on_hand_made_runs(hand_ledger, claim_id):
    row = hand_ledger.loc[claim_id]
    assert (row["verdict"], row["old_verdict"]) == EXPECTED[claim_id]


def test_the_ledgers_numbers_on_hand_made_runs(hand_ledger, plan):
    assert hand_ledger.loc["fewer_noise", "estimate"] == pytest.approx(-0.08)
    assert hand_ledger.loc["fewer_noise", "p"] == 2.0**-10  # every seed the same sign: the exact test's floor
    assert hand_ledger.loc["longer_dropped", "n_seeds"] == 9
    assert "seed 3 dropped" in hand_ledger.loc["longer_dropped", "notes"]
    low, high = hand_ledger.loc["rise_noise", ["ci_low", "ci_high"]]
    assert low < np.log(1.2) < high
    fam = hand_ledger[hand_ledger["in_family"]]
    assert (fam["p_holm"] >= fam["p"] - 1e-15).all() and hand_ledger.loc["ordering", "p_holm"] != 0
    assert fam["p_holm"].to_numpy() == pytest.approx(st.holm(fam["p"].to_numpy()))


def test_holm_turns_a_nominal_pass_into_a_fail(plan):
    runs = hand_made_runs()
    sel = (runs["model"] == "aware") & (runs["scenario"] == "mask_pos")
    runs.loc[sel, "collision_rate"] = [0.06] * 7 + [0.12] * 3  # aware - unaware: -0.04 on 7 seeds, +0.02 on 3
    row = ap.judge(runs, plan).set_index("claim_id").loc["fewer_mask_pos"]
    assert 0.005 < row["p"] <= 0.05 < row["p_holm"]
    assert row["verdict"] == "FAIL"


def test_below_the_minimum_seeds_there_is_no_verdict(plan):
    ledger = ap.judge(hand_made_runs(seeds=5), plan)
    assert ledger["verdict"].str.startswith("no verdict (").all()
    assert ledger.set_index("claim_id").loc["longer_dropped", "verdict"] == "no verdict (4 < 8 seeds)"  # seed 3 dropped
    assert ledger.set_index("claim_id").loc["rise_mask_pos", "old_verdict"] == "PASS"  # the old rule judged 5 seeds
    assert ledger["p_holm"].isna().all()  # no member was tested: nothing to adjust


def _committed_verdicts(claims_md: Path) -> list[str]:
    """The old rule's verdicts of the plan's claims, read by the column's name (a notes column may follow)."""
    rows = [line for line in claims_md.read_text().splitlines() if line.startswith("| ") and "---" not in line]
    cells = [[c.strip() for c in row.strip().strip("|").split("|")] for row in rows]
    column = cells[0].index("verdict: old rule")
    return [row[column] for row in cells[1:12]]


@pytest.mark.parametrize("folder", ["results", "results/chosen"])
def test_the_ledger_on_committed_runs(plan, folder):
    runs = ap.load_runs(ROOT / folder / "runs.csv")
    ledger = ap.judge(runs, plan)
    assert list(ledger["claim_id"]) == list(EXPECTED)
    assert set(ledger["verdict"]) <= {"PASS", "FAIL"}
    # the committed runs hold the plan's held-out seeds; the time to goal pairs only seeds where both reach goals
    timed = ledger["claim_id"] == "longer_dropped"
    assert (ledger.loc[~timed, "n_seeds"] == plan.held_out).all()
    assert ledger.loc[timed, "n_seeds"].between(8, plan.held_out).all()
    tested = ledger[ledger["kind"] != "ordering"]
    assert tested["p"].between(0, 1).all() and (tested["ci_low"] <= tested["ci_high"]).all()
    # the old rule, reimplemented, gives the committed claims.md's verdicts (written by pipelines/paper_results.py)
    assert list(ledger["old_verdict"]) == _committed_verdicts(ROOT / folder / "claims.md")
    text = ap.render_ledger(ledger, plan.hash, plan, f"{folder}/runs.csv")
    assert plan.hash in text and text.count("\n| ") == 1 + 11


def test_the_chosen_settings_pass_the_clear_rises(plan):
    ledger = ap.judge(ap.load_runs(ROOT / "results/chosen/runs.csv"), plan).set_index("claim_id")
    for claim_id in ("rise_noise", "rise_dropped", "rise_mask_pos"):
        assert ledger.loc[claim_id, "verdict"] == "PASS" and ledger.loc[claim_id, "estimate"] > 0
    assert ledger.loc["rise_mask_vel", "verdict"] == "FAIL"


@pytest.mark.slow  # paper_results.table1 imports pipelines.config, hence torch (3 s); the committed claims.md check is fast
def test_the_old_rule_is_paper_results_rule(plan):
    """On hand-made runs the reimplemented old rule gives pipelines/paper_results.py's verdicts."""
    try:
        from pipelines import paper_results as old
    except ImportError:  # the refactor moves it
        old = pytest.importorskip("pipelines.reporting.claims")
    runs = hand_made_runs()
    lines = old.claims(runs, old.table1(runs))
    theirs = [line.strip(" |").split(" | ")[-1] for line in lines[:11]]
    assert list(ap.judge(runs, plan)["old_verdict"]) == theirs


# ----------------------------------------------------------------------------------------- the power


@pytest.fixture(scope="module")
def chosen_power(plan) -> pd.DataFrame:
    return ap.power_table(ap.load_source(plan.source("chosen"), plan, ROOT), plan, "chosen").set_index("claim_id")


def test_power_table_on_the_chosen_tuning_runs(chosen_power, plan):
    assert (chosen_power["n_tuning"].drop("longer_dropped") == 5).all()
    assert chosen_power.loc["rise_mask_pos", "seeds_needed"] == 8  # a huge effect: the sign-flip floor at 0.005
    assert chosen_power.loc["rise_mask_pos", "power_at_plan"] == pytest.approx(1.0)
    assert pd.isna(chosen_power.loc["rise_mask_vel", "seeds_needed"])  # the tuning seeds see it fall
    assert "not reachable" in chosen_power.loc["rise_mask_vel", "note"]
    assert "no time_to_goal" in chosen_power.loc["longer_dropped", "note"]
    assert "weakest adjacent pair" in chosen_power.loc["ordering", "note"]
    row = chosen_power.loc["fewer_mask_pos"]
    assert row["power_at_plan"] == pytest.approx(
        st.power(row["effect_mean"], row["effect_sd"], plan.held_out, 0.005, "less")
    )
    assert st.power(row["effect_mean"], row["effect_sd"], int(row["seeds_needed"]), 0.005, "less") >= 0.8
    assert st.power(row["effect_mean"], row["effect_sd"], int(row["seeds_needed"]) - 1, 0.005, "less") < 0.8


def test_the_power_analysis_never_reads_held_out_seeds(plan):
    held_out = ap.Source("held_out", "results/chosen/runs.csv", {"model": "aware"}, "seed_count")
    with pytest.raises(ValueError, match="are not tuning seeds"):
        ap.load_source(held_out, plan, ROOT)
    with pytest.raises(ValueError, match="no row of"):
        ap.load_source(
            ap.Source("none", "results/diagnosis/chosen_runs.csv", {"setting": "x"}, "seed_count"), plan, ROOT
        )


def _power_rows(needs):
    return pd.DataFrame(
        [
            {
                "source": "s",
                "role": "seed_count",
                "claim_id": f"c{i}",
                "in_family": True,
                "effect_mean": 0.0 if n is not False else np.nan,
                "seeds_needed": None if n in (None, False) else n,
            }
            for i, n in enumerate(needs)
        ]
    )


def test_the_seed_count_rule(plan):
    assert ap.seed_count(_power_rows([12, 30, None]), plan).n == 30
    rule = ap.seed_count(_power_rows([12, 90, None, False]), plan)
    assert rule.n == 40 and rule.capped == ("s/c1 (needs 90)",)
    assert rule.unreachable == ("s/c2",) and rule.no_power == ("s/c3",)
    assert ap.seed_count(_power_rows([3]), plan).n == plan.min_seeds


# -------------------------------------------------------------------------------------------- the CLI


def test_plan_md_is_what_the_cli_writes(tmp_path, capsys):
    out = tmp_path / "PLAN.md"
    assert ap.main(["--plan", str(PLAN), "--root", str(ROOT), "--out", str(out)]) == 0
    assert out.read_text() == (ROOT / "results" / "PLAN.md").read_text(), "results/PLAN.md is stale: regenerate it"
    assert "N = 40" in capsys.readouterr().err


def test_cli_judges_a_runs_table(tmp_path, capsys):
    out = tmp_path / "ledger.md"
    args = [
        "--plan",
        str(PLAN),
        "--root",
        str(ROOT),
        "--judge",
        str(ROOT / "results/chosen/runs.csv"),
        "--power-source",
        "chosen",
        "--out",
        str(out),
        "--csv",
        str(tmp_path / "ledger.csv"),
    ]
    assert ap.main(args) == 0
    assert ap.plan_hash(PLAN) in out.read_text() and len(pd.read_csv(tmp_path / "ledger.csv")) == 11


@pytest.mark.parametrize(
    "args, message",
    [
        (["--judge", "no/such/runs.csv"], "no runs file no/such/runs.csv"),
        (["--plan", "no/such/plan.yaml"], "No such file"),
        (["--judge", "BAD_CSV"], "lacks the column(s) model"),
        (["--judge", str(ROOT / "results/runs.csv"), "--power-source", "bogus"], "no power source 'bogus'"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, args, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    args = [str(bad) if a == "BAD_CSV" else a for a in args]
    assert ap.main(["--plan", str(PLAN), "--root", str(ROOT), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as done:
        ap.main(["--help"])
    assert done.value.code == 0 and "--judge RUNS_CSV" in capsys.readouterr().out


def test_no_traceback_in_a_process():
    done = subprocess.run(
        [sys.executable, "-m", "pipelines.reporting.analysis_plan", "--judge", "missing.csv"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr and "no runs file" in done.stderr


def test_exhaustive_enumeration_agrees_on_a_ledger_p(plan):
    """The ledger's exact p-value is the share of all 2^n sign patterns, as enumerated by hand."""
    runs = hand_made_runs()
    d = ap.paired_differences(runs, plan.claim("rise_dropped")).to_numpy()
    sums = np.array(list(itertools.product([-1, 1], repeat=len(d)))) @ d
    by_hand = np.mean(sums >= d.sum() - 1e-12)
    assert ap.judge(runs, plan).set_index("claim_id").loc["rise_dropped", "p"] == pytest.approx(by_hand)
