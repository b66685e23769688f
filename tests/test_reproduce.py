"""`make reproduce` end to end at the smoke budget: every output, traceable to tracked runs."""

import pandas as pd

from pipelines import reproduce


def test_reproduce_at_smoke_budget(tmp_path):
    out = tmp_path / "results"
    args = ["--budget", "smoke", "--seeds", "2", "--n-jobs", "2", "--out", str(out), "progress=false",
            f"paths.cache={tmp_path / 'cache'}", f"tracking.uri=sqlite:///{tmp_path / 'db.sqlite'}",
            f"tracking.artifact_root={tmp_path / 'art'}"]  # fmt: skip
    assert reproduce.main(args) == 0
    expected = {"table1.csv", "table1.md", "table1.tex", "collisions.png", "claims.md", "README.md",
                "local_minima.png", "novelty_1d.png", "runs.csv", "regional_uncertainty.png", "trajectories.png"}  # fmt: skip
    assert expected <= {p.name for p in out.iterdir()}
    table = pd.read_csv(out / "table1.csv")
    assert table["paper_mean"].tolist() == [0.363, 0.820, 1.93, 1.37, 2.41]
    assert (table["seeds"] == 2).all() and table["ours_mean"].notna().all()
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 2 * 2 * 5 and runs["run_id"].str.len().min() == 32  # every number names its MLflow run
    claims = [
        line for line in (out / "claims.md").read_text().splitlines() if line.startswith("| ") and "verdict" not in line
    ]
    assert len(claims) == 15 and all(("PASS" in c) != ("FAIL" in c) or "n/a" in c for c in claims)
    assert "budget: `smoke`" in (out / "README.md").read_text()


def test_reproduce_rejects_bad_arguments(tmp_path, capsys):
    assert reproduce.main(["--budget", "huge", "--out", str(tmp_path / "r")]) == 2
    assert "unknown budget 'huge'; valid: ['paper', 'quick', 'smoke']" in capsys.readouterr().err
    assert reproduce.main(["--seeds", "1", "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r").exists()
