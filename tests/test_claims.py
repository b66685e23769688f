"""The claims files: every claim by the analysis plan and by the old rule, the plan's hash, the sessions' size named
as a choice beside the paper's bound, the stated and chosen columns side by side, and the plan committed before the
results it judges."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from omegaconf import OmegaConf

from pipelines import reproduce
from pipelines.planning.config import CONF_DIR, compose_config
from pipelines.reporting import analysis_plan as ap
from pipelines.reporting import claims, comparison, report

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("clean", "noise", "dropped", "mask_vel", "mask_pos")
#: Per scenario the aware model's summed variance over training's, and (aware, unaware) collision rates.
RATIO = {"clean": 1.0, "noise": 1.5, "dropped": 2.0, "mask_vel": 0.9, "mask_pos": 3.0, "blur": 1.2}
COLLISIONS = {"noise": (0.02, 0.10), "mask_pos": (0.08, 0.10)}


@pytest.fixture(scope="module")
def plan() -> ap.Plan:
    return ap.load_plan(claims.PLAN_PATH)


def hand_made_runs(seeds: int = 10, extra: tuple[str, ...] = ()) -> pd.DataFrame:
    """Both models on every scenario of each seed. Masked position: aware collides 0.02 less on every seed, but the
    seeds' rates spread from 0.10 to 0.28, so the paired test sees it and the unpaired intervals overlap."""
    noise = np.random.default_rng(0).standard_normal((seeds, len(SCENARIOS) + len(extra)))
    rows = []
    for seed in range(seeds):
        for j, scenario in enumerate((*SCENARIOS, *extra)):
            for model in ("aware", "unaware"):
                aware, unaware = COLLISIONS.get(scenario, (0.04, 0.04))
                spread = 0.02 * seed if scenario == "mask_pos" else 0.002 * (seed % 3)
                rows.append(
                    {
                        "run_id": f"{model}-{scenario}-{seed}",
                        "model": model,
                        "seed": seed,
                        "scenario": scenario,
                        "collision_rate": (aware if model == "aware" else unaware) + spread,
                        "goal_rate": 0.9,
                        "timeout_rate": 0.05,
                        "time_to_goal": 7.0 + (0.5 if model == "unaware" else 0.0) + 0.1 * (seed % 2),
                        "uncertainty_sum_var": 0.01 * (1 + 0.1 * seed) * RATIO[scenario] * (1 + 0.05 * noise[seed, j]),
                    }
                )
    return pd.DataFrame(rows)


def local_minima(seeds: int = 5) -> pd.DataFrame:
    """The local-minima study's last cycles: the constant schedule ends at 0.8 in the challenging case, 0.2 rising."""
    cases = (("easy", 200.0, 0.0), ("easy", -50000.0, 0.0), ("challenging", 200.0, 0.8), ("challenging", -50000.0, 0.2))
    rows = [
        {"seed": s, "cycle": cycle, "layout": layout, "lambda_var_start": start, "lambda_var_end": 200.0}
        | {"run_id": f"{layout}-{start}-{s}", "collision_rate": rate}
        for s in range(seeds)
        for layout, start, rate in cases
        for cycle in (0, 1)
    ]
    return pd.DataFrame(rows)


def table_cells(text: str, first: str) -> tuple[list[str], list[list[str]]]:
    """The header and the rows' cells of the table whose header starts with ``first``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first}"))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("| "):
            break
        rows.append(comparison._cells(line))
    return comparison._cells(lines[start]), rows


def table_rows(text: str, first: str) -> list[dict[str, str]]:
    """The rows of the table whose header starts with ``first``, by header name."""
    header, rows = table_cells(text, first)
    return [dict(zip(header, row, strict=True)) for row in rows]


@pytest.fixture(scope="module")
def written(tmp_path_factory, plan):
    """A claims file of hand-made runs with the side studies (local minima) and a scenario the paper has not."""
    runs = hand_made_runs(extra=("blur",))
    path = tmp_path_factory.mktemp("claims") / "claims.md"
    claims.write_claims(path, runs, claims.table1(runs), local_minima(), None, "paper", None, "table1")
    return runs, path.read_text(), path


def test_every_plan_claim_gets_both_rules_and_the_file_records_the_plan(written, plan):
    runs, text, _ = written
    assert claims.recorded_plan(text) == ("conf/analysis_plan.yaml", plan.hash)
    ledger, _, source = claims.judge_by_plan(runs, "table1", plan)
    assert source.name == "stated" and ledger["power_tuning"].notna().any()
    old = {c.id: c for c in claims.old_rule_claims(runs, claims.table1(runs), local_minima())}
    rows = table_rows(text, "claim | plan id")
    assert [r["plan id"] for r in rows] == [f"`{c.id}`" for c in plan.claims]
    for row, r in zip(rows, ledger.itertuples(), strict=True):
        assert row["verdict: plan"] == r.verdict and row["paired seeds"] == str(r.n_seeds)
        assert row["plan: estimate [95 % CI]"] == ap.format_estimate(r) and row["power"] == ap.format_power(
            r.power_tuning
        )
        if r.kind != "ordering":
            assert row["p"] == ap.format_p(r.p) and row["Holm p"] == ap.format_p(r.p_holm)
        mine = old[r.claim_id]
        assert (row["claim"], row["verdict: old rule"], row["seeds"]) == (mine.claim, mine.verdict, str(mine.seeds))
    by_id = {r["plan id"].strip("`"): r for r in rows}
    # Paired seeds see what unpaired intervals do not: the two rules disagree, and both verdicts are shown.
    assert by_id["fewer_mask_pos"]["verdict: plan"] == "PASS" and by_id["fewer_mask_pos"]["verdict: old rule"] == "FAIL"
    assert by_id["rise_mask_vel"]["verdict: plan"] == "FAIL" and by_id["rise_noise"]["verdict: plan"] == "PASS"
    assert "(x1.5" in by_id["rise_noise"]["plan: estimate [95 % CI]"]
    assert f"PASS by the plan: {int((ledger['verdict'] == 'PASS').sum())} of {len(ledger)}" in text


def test_the_results_pages_count_both_verdicts(written):
    runs, text, _ = written
    counts = report.verdicts(text)  # pipelines.reporting.report's ledger summary: the columns named "verdict..."
    ledger, _, _ = claims.judge_by_plan(runs, "table1")
    assert counts["verdict: plan"]["PASS"] == int((ledger["verdict"] == "PASS").sum())
    assert sum(counts["verdict: old rule"].values()) == len(ledger) and sum(counts["verdict"].values()) == 3


def test_claims_outside_the_plan_keep_the_old_rule_and_say_so(written):
    runs, text, _ = written
    assert "## Claims outside the analysis plan, by the old rule only" in text
    assert "only the old rule judges them" in text and "a scenario the paper does not have" in text
    outside = table_rows(text, "claim | paper | ours")
    expected = [c for c in claims.old_rule_claims(runs, claims.table1(runs), local_minima()) if c.id == "rise_blur"]
    expected += claims._local_minima_claims(local_minima())
    assert [(r["claim"], r["verdict"]) for r in outside] == [(c.claim, c.verdict) for c in expected]
    assert [r["claim"] for r in outside][1:] == [
        "Challenging case: increasing lambda_v ends with fewer collisions than constant",
        "Easy case: both schedules end near zero collisions",
    ]
    assert "| `" not in text.split("## Claims outside")[1]  # no plan id: no plan verdict


def test_the_claims_file_names_the_budget_as_a_choice_beside_the_papers_bound(written, plan):
    _, text, _ = written
    assert claims.PAPER_DECISION_BOUND == 37_500
    assert text.startswith(
        "Claims of the paper at budget `paper` (seeds, i.e. training sessions, per study: table1 10)."
    )
    assert (
        "Sessions of `table1`: 40 cycles x 256 episodes x 300 training steps per cycle, evaluated on 50 episodes per "
        "scenario and seed (budget `paper`, `conf/budget/paper.yaml`). The training size is a choice: the paper "
        "states none; its own timing bounds a session at about 37,500 decisions (20 minutes of training at 32 ms per "
        "decision)."
    ) in text
    assert f"**Fewer seeds than the plan's {plan.held_out}** (at most 10 here)" in text
    power = "Power: of the plan's test with this run's paired seeds, at the effect on the tuning seeds of its source"
    assert f"{power} `stated`" in text and "no tuning runs of the stated column exist." in text


def test_the_sessions_are_those_the_study_runs_with():
    chosen = claims.sessions_words("table1_chosen", "paper")
    assert (
        "40 cycles x 256 episodes x 100 training steps" in chosen
        and "(budget `chosen`, `conf/budget/chosen.yaml`)" in chosen
    )
    minima = claims.sessions_words("local_minima", "paper")
    assert (
        "12 cycles x 32 episodes x 100 training steps" in minima and "with the study's budget.num_cycles=12" in minima
    )
    assert "4 episodes per scenario" in claims.sessions_words("table1", "smoke")
    assert "is no option of conf/budget/" in claims.sessions_words("table1", "unknown")


def test_the_budget_and_study_files_state_the_papers_bound():
    bound = f"{claims.PAPER_DECISION_BOUND:,} decisions"
    files = ("conf/budget/paper.yaml", "conf/budget/chosen.yaml", "conf/studies/table1.yaml")
    for path in (*files, "conf/studies/table1_chosen.yaml"):
        text = (ROOT / path).read_text()
        assert bound in text and "a choice" in text.lower(), path
    assert "the paper's counts" not in (ROOT / "conf/budget/paper.yaml").read_text()


def test_below_the_plans_minimum_there_is_no_plan_verdict_but_the_old_rule_judges(tmp_path, plan):
    runs = hand_made_runs(seeds=5)
    path = claims.write_claims(tmp_path / "claims.md", runs, claims.table1(runs), study="gentle", budget="paper")
    rows = {r["plan id"].strip("`"): r for r in table_rows(path.read_text(), "claim | plan id")}
    assert all(r["verdict: plan"] == f"no verdict (5 < {plan.min_seeds} seeds)" for r in rows.values())
    assert rows["fewer_noise"]["verdict: old rule"] == "PASS"
    assert "Power: n/a, the plan has no tuning runs of this study's settings." in path.read_text()


def test_the_power_sources_are_the_plans_and_name_studies_with_claims(plan):
    assert set(claims.POWER_SOURCES.values()) <= {s.name for s in plan.sources}
    for study in claims.POWER_SOURCES:
        assert "table1" in reproduce.load_study(study).outputs


@pytest.mark.parametrize("study", ["table1", "table1_chosen"])
def test_the_paper_budget_seed_count_is_the_plans(study, plan):
    loaded = reproduce.load_study(study)
    assert loaded.seed_start == 0 and loaded.seeds["paper"] == plan.held_out


# --------------------------------------------------------------------------- stated against chosen


def test_the_side_by_side_shows_both_rules_for_both_columns(tmp_path, plan):
    stated, chosen = tmp_path / "results", tmp_path / "results" / "chosen"
    chosen.mkdir(parents=True)
    for folder, runs, minima in ((stated, hand_made_runs(), local_minima()), (chosen, hand_made_runs(12), None)):
        study = comparison.study_of_folder(folder)
        claims.write_claims(folder / "claims.md", runs, claims.table1(runs), minima, None, "paper", None, study)
    out = tmp_path / "side.md"
    comparison.write_side_by_side(stated / "claims.md", chosen / "claims.md", out, ["`x` = 1, not 2 (evidence)"])
    text = out.read_text()
    assert text.count(f"judged by the analysis plan `conf/analysis_plan.yaml` (sha256 `{plan.hash}`)") == 2
    assert "(study `table1`)" in text and "(study `table1_chosen`)" in text and "not judged by the same" not in text
    assert "x 300 training steps" in text and "x 100 training steps" in text and "37,500 decisions" in text
    assert "- `x` = 1, not 2 (evidence)" in text
    header, rows = table_cells(text, "claim | paper | stated")
    assert header[2:7] == ["stated: plan estimate", "Holm p", "plan", "old rule: ours", "old rule"]
    assert header[7:] == ["chosen: plan estimate", "Holm p", "plan", "old rule: ours", "old rule"]
    by_claim = {row[0]: row for row in rows}
    masked = by_claim["Aware collides less than unaware under masked pos. info."]
    assert (masked[4], masked[6], masked[9], masked[11]) == ("PASS", "FAIL", "PASS", "FAIL")  # plan, old rule, twice
    easy = by_claim["Easy case: both schedules end near zero collisions"]
    assert (easy[4], easy[6], easy[7]) == (comparison.NOT_JUDGED, "PASS", "not run")
    plan_passes = [sum(row[i] == "PASS" for row in rows) for i in (4, 9)]
    assert f"PASS: stated by the plan {plan_passes[0]} of 11, by the old rule " in text
    assert f"; chosen by the plan {plan_passes[1]} of 11, by the old rule " in text


def test_the_side_by_side_reads_a_claims_file_made_before_the_plan(tmp_path):
    old = tmp_path / "claims.md"
    runs = hand_made_runs()
    rows = claims.CLAIMS_HEADER + claims.claims(runs, claims.table1(runs))
    old.write_text(claims.claims_intro("paper", {"table1": 10}) + "\n".join(rows) + "\n")
    new = tmp_path / "chosen" / "claims.md"
    new.parent.mkdir()
    claims.write_claims(new, runs, claims.table1(runs), study="table1_chosen", budget="paper")
    out = tmp_path / "side.md"
    comparison.write_side_by_side(old, new, out, [])
    text = out.read_text()
    assert "judged by the old rule only (the file records no analysis plan)" in text
    assert "**The two columns were not judged by the same analysis plan**" in text
    parsed = comparison.parse_claims(old)
    assert len(parsed) == 11 and {r["plan"] for r in parsed.values()} == {comparison.NOT_JUDGED}


def _flat(node, prefix: str = "") -> dict[str, object]:
    if isinstance(node, dict):
        return {k: v for key, value in node.items() for k, v in _flat(value, f"{prefix}{key}.").items()}
    return {prefix.rstrip("."): node}


def _composed(study: str) -> dict[str, object]:
    """The study's config at the paper budget (its settings and budget; one model and scenario)."""
    loaded = reproduce.load_study(study)
    settings = [o for o in loaded.sweep if o.startswith("+setting=")]
    cfg = compose_config([*loaded.budget["paper"], *settings, "model=aware", "+scenario=clean"])
    return _flat(OmegaConf.to_container(cfg))


def test_the_chosen_column_names_every_departure_from_the_stated_one():
    stated, chosen = _composed("table1"), _composed("table1_chosen")
    labels = {"setting_name", "budget.name"}  # tags, not settings
    differ = {k for k in stated.keys() | chosen.keys() if stated.get(k) != chosen.get(k)} - labels
    lines = comparison.departures(CONF_DIR / "setting" / "chosen.yaml")
    named = {line.split("`")[1] for line in lines}
    assert differ == named == {"mpc.lambda_var_start", "training.label", "budget.train_steps_per_cycle"}
    assert all(line.startswith("`") and "results/" in line for line in lines), lines  # each with its evidence
    assert stated["training.label"] == "episode" and stated["env.dt"] == 0.2 and stated["pedestrian.policy"] == "labrvo"
    assert stated["mpc.lambda_var_start"] == -50000.0 and stated["budget.name"] == "paper"


def test_restate_rejudges_the_committed_runs_in_a_copy(tmp_path, plan):
    copy = tmp_path / "results"
    (copy / "chosen").mkdir(parents=True)
    for name in ("runs.csv", "local_minima.csv", "novelty_1d.csv", "claims.md"):
        shutil.copy(ROOT / "results" / name, copy / name)
    for name in ("runs.csv", "claims.md"):
        shutil.copy(ROOT / "results" / "chosen" / name, copy / "chosen" / name)
    for folder, study in ((copy, "table1"), (copy / "chosen", "table1_chosen")):
        committed = {claim: row["old"] for claim, row in comparison.parse_claims(folder / "claims.md").items()}
        text = comparison.restate(folder, "paper").read_text()
        assert claims.recorded_plan(text)[1] == plan.hash and f"per study: {study} {plan.held_out}" in text
        assert f"restate {folder.name} --budget paper" in text
        assert "Fewer seeds than the plan's" not in text  # the committed runs hold the plan's seeds
        rows = table_rows(text, "claim | plan id")
        assert len(rows) == len(plan.claims) and {r["verdict: plan"] for r in rows} <= {"PASS", "FAIL"}
        restated = comparison.parse_claims(folder / "claims.md")
        assert {claim: row["old"] for claim, row in restated.items()} == committed  # the old rule: the same verdicts
        judged = ap.judge(ap.read_runs_csv(folder / "runs.csv"), plan)
        assert [r["verdict: plan"] for r in rows] == list(judged["verdict"])
    side = tmp_path / "side.md"
    comparison.write_side_by_side(copy / "claims.md", copy / "chosen" / "claims.md", side, [])
    assert side.read_text().count(f"(sha256 `{plan.hash}`)") == 2


def test_a_results_folder_is_its_studys():
    assert comparison.study_of_folder(ROOT / "results") == "table1"
    assert comparison.study_of_folder(ROOT / "results" / "chosen") == "table1_chosen"
    assert comparison.study_of_folder(ROOT / "results" / "gentle") == "gentle"


# ------------------------------------------------------------------------ the plan precedes the results


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout


def plan_commit(repo: Path, plan_path: str, digest: str) -> str | None:
    """The earliest commit (of the history of HEAD, every branch merged into it) whose ``plan_path`` hashes to
    ``digest`` (the first 16 hex digits of its sha256, as :func:`pipelines.reporting.analysis_plan.plan_hash`)."""
    for commit in git(repo, "log", "--reverse", "--full-history", "--format=%H", "--", plan_path).split():
        shown = subprocess.run(["git", "-C", str(repo), "show", f"{commit}:{plan_path}"], capture_output=True)
        if shown.returncode == 0 and hashlib.sha256(shown.stdout).hexdigest()[:16] == digest:
            return commit
    return None


def plan_precedes(repo: Path, claims_path: str) -> str | None:
    """Check that the plan a committed claims file records was committed before the file: the commit that first
    added the plan with that hash is an ancestor of (or is) the commit that last changed the claims file. None for a
    file that records no plan (not judged by the plan); else the plan's commit. AssertionError when it fails."""
    record = claims.recorded_plan(git(repo, "show", f"HEAD:{claims_path}"))
    if record is None:
        return None
    path, digest = record
    results = git(repo, "log", "-1", "--format=%H", "--", claims_path).strip()
    first = plan_commit(repo, path, digest)
    assert first is not None, f"{claims_path} records plan {digest}, which no committed version of {path} has"
    ancestor = subprocess.run(["git", "-C", str(repo), "merge-base", "--is-ancestor", first, results])
    assert ancestor.returncode == 0, (
        f"{claims_path} (last changed in {results[:10]}) was judged by plan {digest}, first committed in "
        f"{first[:10]}, which does not precede it"
    )
    return first


def _checkout_or_skip(repo: Path) -> None:
    if shutil.which("git") is None:
        pytest.skip("git is not installed: the plan-before-results check reads the history")
    inside = subprocess.run(["git", "-C", str(repo), "rev-parse", "--is-inside-work-tree"], capture_output=True)
    if inside.returncode != 0:
        pytest.skip(f"{repo} is not a git checkout: the plan-before-results check needs its history")
    if git(repo, "rev-parse", "--is-shallow-repository").strip() == "true":
        pytest.skip(f"{repo} is a shallow clone: the plan's commit may lie outside its history")


def test_every_committed_claims_file_was_judged_by_a_plan_committed_before_it():
    _checkout_or_skip(ROOT)
    files = [f for f in git(ROOT, "ls-files", "--", "results").split() if Path(f).name.startswith("claims")]
    assert "results/claims.md" in files and "results/claims_stated_vs_chosen.md" in files
    judged = {f: plan_precedes(ROOT, f) for f in files}  # None: the file records no plan, so none judged it
    assert all(v is None or len(v) == 40 for v in judged.values())


def _repo(path: Path) -> Path:
    if shutil.which("git") is None:
        pytest.skip("git is not installed: the plan-before-results check reads the history")
    path.mkdir(parents=True)
    git(path, "init", "-q", "-b", "main")
    git(path, "config", "user.email", "test@example.com")
    git(path, "config", "user.name", "test")
    return path


def _commit(repo: Path, message: str, files: dict[str, str]) -> str:
    for name, text in files.items():
        (repo / name).parent.mkdir(parents=True, exist_ok=True)
        (repo / name).write_text(text)
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", message)
    return git(repo, "rev-parse", "HEAD").strip()


def _record(plan_text: str) -> str:
    """What a claims file judged by a plan of this text says (as pipelines.reporting.claims writes it)."""
    digest = hashlib.sha256(plan_text.encode()).hexdigest()[:16]
    return f"Judged by the analysis plan `conf/analysis_plan.yaml` (sha256 `{digest}`; ...) and by the old rule.\n"


PLAN = "conf/analysis_plan.yaml"


def test_the_plan_before_results_check_on_a_history_it_builds(tmp_path):
    repo = _repo(tmp_path / "repo")
    v1 = _commit(repo, "plan v1", {PLAN: "version: 1\n"})
    _commit(repo, "results judged by v1", {"results/claims.md": _record("version: 1\n")})
    _commit(repo, "plan v2", {PLAN: "version: 2\n"})
    files = {PLAN: "version: 3\n", "results/together.md": _record("version: 3\n")}
    together = _commit(repo, "plan v3 and results judged by it, in one commit", files)
    _commit(repo, "results judged by a plan committed after them", {"results/early.md": _record("version: 4\n")})
    _commit(repo, "plan v4", {PLAN: "version: 4\n"})
    _commit(repo, "results judged by no committed plan", {"results/stray.md": _record("version: 9\n")})
    _commit(repo, "results judged by no plan", {"results/old.md": "| claim | paper | ours | seeds | verdict |\n"})

    assert plan_precedes(repo, "results/claims.md") == v1
    assert plan_precedes(repo, "results/together.md") == together  # the same commit counts
    assert plan_precedes(repo, "results/old.md") is None  # no hash recorded: not judged by the plan
    with pytest.raises(AssertionError, match="does not precede it"):
        plan_precedes(repo, "results/early.md")
    with pytest.raises(AssertionError, match="no committed version"):
        plan_precedes(repo, "results/stray.md")
    # The plan changed back to an earlier text: the first commit that had that text is the plan's.
    _commit(repo, "plan back to v1", {PLAN: "version: 1\n"})
    _commit(repo, "results judged by v1 again", {"results/again.md": _record("version: 1\n")})
    assert plan_precedes(repo, "results/again.md") == v1
    # A results file changed later keeps passing; its last change is what the plan must precede.
    _commit(repo, "results of v1 rewritten", {"results/claims.md": _record("version: 1\n") + "more\n"})
    assert plan_precedes(repo, "results/claims.md") == v1


def test_a_plan_on_a_branch_merged_after_the_results_does_not_precede_them(tmp_path):
    repo = _repo(tmp_path / "repo")
    _commit(repo, "start", {"README": "x\n"})
    git(repo, "checkout", "-q", "-b", "side")
    _commit(repo, "plan on a side branch", {PLAN: "version: 1\n"})
    git(repo, "checkout", "-q", "main")
    _commit(repo, "results", {"claims.md": _record("version: 1\n")})
    with pytest.raises(AssertionError, match="no committed version"):  # the side branch is not in HEAD's history
        plan_precedes(repo, "claims.md")
    git(repo, "merge", "-q", "--no-edit", "side")
    assert plan_commit(repo, PLAN, hashlib.sha256(b"version: 1\n").hexdigest()[:16]) is not None
    with pytest.raises(AssertionError, match="does not precede it"):  # merged after the results: not before them
        plan_precedes(repo, "claims.md")


def test_the_budget_files_compose_to_what_their_comments_say():
    paper = OmegaConf.to_container(compose_config(["budget=paper"]).budget)
    chosen = OmegaConf.to_container(compose_config(["budget=chosen"]).budget)
    assert {k: v for k, v in chosen.items() if paper[k] != v} == {"name": "chosen", "train_steps_per_cycle": 100}
    assert yaml.safe_load((CONF_DIR / "budget" / "paper.yaml").read_text())["eval_episodes"] == 50
    assert "eval_episodes" not in (CONF_DIR / "budget" / "chosen.yaml").read_text()  # the paper's 50, defined once
