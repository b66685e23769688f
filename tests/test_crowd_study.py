"""The crowd study: the paper's agent on CrowdNav's protocol, the merged provenance of results/crowd, the command."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

from pipelines import crowd_study
from pipelines.reporting import provenance as prov
from safenav.agent.crowdnav_agent import EnsembleRobot, crowd_observations
from safenav.agent.estimators.deepset import DeepSetConfig, DeepSetEnsemble
from safenav.agent.mpc import CostWeights
from safenav.agent.policy import EnsembleAgent
from safenav.env.crowdnav import CrowdState, get_scenario, run_cases
from safenav.env.environment import PedestrianAvoidanceVectorEnv
from safenav.env.sim import EnvConfig, obs_dim


def test_the_protocol_observation_is_the_environments():
    """The same world state gives the project's environment's observation, slots nearest first, in float32."""
    env = PedestrianAvoidanceVectorEnv(4, **EnvConfig(num_pedestrians=5, pedestrian="labrvo").to_kwargs())
    obs, _ = env.reset(seed=7)
    for _ in range(6):  # some steps, so the velocities are not zero and the heading has turned
        obs, *_ = env.step(np.array([0, 3, 7, 10]))
    world = env.sim.true_state()
    sc = dataclasses.replace(get_scenario("circle_crossing"), num_humans=5, human_radius=0.5)
    state = CrowdState(
        scenario=sc,
        cases=np.arange(4),
        robot_position=world["robot_position"],
        robot_velocity=world["robot_velocity"],
        robot_heading=world["robot_heading"],
        robot_goal=world["robot_goal"],
        human_position=world["pedestrian_position"],
        human_velocity=world["pedestrian_velocity"],
        human_goal=world["pedestrian_goal"],
        time=np.zeros(4),
        active=np.ones(4, dtype=bool),
    )
    np.testing.assert_allclose(crowd_observations(state), obs, atol=1e-5, rtol=0)


def robot(humans: int, cases: int) -> EnsembleRobot:
    est = DeepSetEnsemble(DeepSetConfig(obs_dim=obs_dim(humans)), generator=torch.Generator().manual_seed(0)).eval()
    agent = EnsembleAgent(est, CostWeights(200.0), cases, dt=0.25, generator=torch.Generator().manual_seed(0))
    return EnsembleRobot(agent, "aware")


def test_the_agent_drives_crowdnav_cases_as_a_unicycle_at_its_preferred_speed():
    sc = get_scenario("circle_crossing_visible")
    run = run_cases(sc, robot(5, 3), 3, record_trajectories=True)
    assert len(run.records) == 3 and {r.outcome for r in run.records} <= {"success", "collision", "timeout"}
    speeds = np.hypot(*run.robot_velocities[:, 0].T)
    np.testing.assert_allclose(speeds, sc.robot_v_pref)
    with pytest.raises(ValueError, match=r"takes 32 floats for 3 episodes; the scenario has 10 humans \(62 floats\)"):
        run_cases(dataclasses.replace(sc, num_humans=10), robot(5, 3), 3)
    with pytest.raises(TypeError, match="EnsembleAgent"):
        EnsembleRobot(object())


def test_a_folder_keeps_every_commands_entry(tmp_path):
    folder = tmp_path / "crowd"
    header = prov.run_header(prov.Provenance("a" * 40, False, {"one": "1" * 16}), "cmd one", "crowd", [], 1.0, "none")
    prov.write_entry(folder, header, "one", {"kinds": {"one": "1" * 16}, "seeds": [1], "experiment": "one"})
    header2 = prov.run_header(prov.Provenance("b" * 40, False, {"two": "2" * 16}), "cmd two", "crowd", [], 1.0, "none")
    prov.write_entry(folder, header2, "two", {"kinds": {"two": "2" * 16}, "seeds": [2], "commit": "b" * 40})
    data = json.loads((folder / prov.FILE).read_text())
    assert sorted(data["studies"]) == ["one", "two"] and data["commit"] == "b" * 40
    assert data["studies"]["one"]["commit"] == "a" * 40 and data["seeds"] == {"one": [1], "two": [2]}
    assert data["mlflow"]["experiments"]["one"]["experiment"] == "one"
    status = prov.folder_status(folder, "crowd", ["one", "two"], {"one": "1" * 16, "two": "2" * 16})
    assert status.current
    (folder / prov.FILE).write_text("[]")
    with pytest.raises(ValueError, match="holds no studies"):
        prov.write_entry(folder, header, "one", {})


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--size", "2x8"], "--size must be three integers >= 1 as CYCLESxEPISODESxSTEPS (e.g. 40x256x100), got '2x8'"),
        (["--seeds", "0"], "must be an integer >= 1, got '0'"),
        (["--budget", "huge"], "argument --budget: invalid choice: 'huge'"),
        (["--seeds", "101"], "--seeds 101 would take tuning seeds (100 and up) into the held-out set; at most 100"),
    ],
)
def test_bad_arguments_are_refused_naming_the_value(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        crowd_study.main([*argv, "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "cache")])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_a_run_that_would_spoil_the_committed_folder_is_refused_before_it_writes(tmp_path, capsys, monkeypatch):
    committed = {p.name: p.read_bytes() for p in (crowd_study.ROOT / "results" / "crowd").iterdir()}
    with pytest.raises(SystemExit) as exit_info:  # other sizes into the plan's folder
        crowd_study.main(["--episodes", "10", "--cache", str(tmp_path / "cache")])
    assert exit_info.value.code == 2 and "goes to another folder: give --out" in capsys.readouterr().err
    out = tmp_path / "out"
    out.mkdir()
    (out / "PLAN.md").write_text("an older plan\n")
    with pytest.raises(SystemExit) as exit_info:  # a plan that is not the code's
        crowd_study.main(["--budget", "smoke", "--out", str(out), "--cache", str(tmp_path / "cache")])
    assert (
        exit_info.value.code == 2 and "differs from the plan in pipelines.crowd_study.PLAN" in capsys.readouterr().err
    )
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "bogus://nowhere")
    with pytest.raises(SystemExit) as exit_info:  # a tracking store it cannot log to, found before any work
        crowd_study.main(["--budget", "smoke", "--out", str(tmp_path / "other"), "--cache", str(tmp_path / "cache")])
    assert exit_info.value.code == 2 and "bogus://nowhere" in capsys.readouterr().err
    assert not (tmp_path / "other").exists() and not (tmp_path / "cache").exists()
    assert [p.name for p in out.iterdir()] == ["PLAN.md"]
    assert {p.name: p.read_bytes() for p in (crowd_study.ROOT / "results" / "crowd").iterdir()} == committed


def test_the_smoke_study_writes_its_tables_figures_and_provenance(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    out, cache = tmp_path / "crowd", tmp_path / "cache"
    argv = ["--budget", "smoke", "--cases", "2", "--out", str(out), "--cache", str(cache), "--jobs", "1"]
    crowd_study.main(argv)
    for name in (
        "PLAN.md",
        "claims.md",
        "table1.md",
        "crowdnav.md",
        "runs.csv",
        "crowdnav.csv",
        "collisions.png",
        "crossing.png",
    ):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "runs.csv").open()))
    tests = {r["test"] for r in rows if r["model"] == "aware"}
    assert tests == {*crowd_study.CONDITIONS, *crowd_study.SHIFTS}
    assert {r["seed"] for r in rows} == {"0", "1"}
    claims = (out / "claims.md").read_text()
    assert all(f"`{c['id']}`" in claims for c in crowd_study.PLAN["claims"]) and "no verdict" in claims
    policies = {r["policy"] for r in csv.DictReader((out / "crowdnav.csv").open())}
    assert policies == {*crowd_study.MODELS, *crowd_study.BASELINES}
    data = json.loads((out / prov.FILE).read_text())
    entry = data["studies"]["crowd_study"]
    assert entry["kinds"] == {"crowd_study": crowd_study.code_hash()} and entry["computed"] == 4
    assert prov.folder_status(out, "crowd", ["crowd_study"], {}).current
    # the collisions by layout count each test's own square crossings (a static member draws more numbers)
    from pipelines.crowd_common import SQUARE_SHARE, env_config
    from safenav.env.layouts import layout_options

    episodes = data["sizes"]["crowd_study"]["episodes"]
    table = (out / "table1.md").read_text()
    for test, crowd in (("clean", env_config(5)), ("shift: static", None)):
        config = crowd or dataclasses.replace(env_config(5), pedestrian=crowd_study.SHIFTS["static"])
        squares = sum(int(layout_options(config, episodes, 20_000 + s, SQUARE_SHARE)[1].sum()) for s in (0, 1))
        assert f"| {test} | square | {squares} |" in table, test
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("crowd_study").experiment_id])
    assert len(runs) == 6 and all(
        "clean.collision_rate" in r.data.metrics for r in runs if "goal_seeker" not in r.info.run_name
    )
    # A second run trains nothing: the sessions come from the cache.
    crowd_study.main(argv)
    assert json.loads((out / prov.FILE).read_text())["studies"]["crowd_study"]["computed"] == 0


def synthetic_rows(aware_rises: bool, aware_safer: bool) -> list[dict]:
    """Twelve seeds of rows. The aware model's variance rises under every condition (or stays flat), the
    unaware one's never does; aware collides less than unaware (or more) except on clean and dropped, equal."""
    rng = np.random.default_rng(0)
    rows = []
    for seed in range(crowd_study.PLAN["held_out_seeds"]):
        for test in crowd_study.CONDITIONS:
            rise = test != "clean" and aware_rises
            variance = {"aware": (0.04 + 0.01 * rng.random()) if rise else 0.02, "unaware": 0.02}
            harder = 0.10 + 0.02 * rng.random()
            if test in ("clean", "dropped"):
                collision = {"aware": 0.05, "unaware": 0.05}
            else:
                collision = {"aware": 0.02, "unaware": harder} if aware_safer else {"aware": harder, "unaware": 0.02}
            for model in crowd_study.MODELS:
                row = {"uncertainty_sum_var": variance[model], "collision_rate": collision[model]}
                rows.append({"seed": seed, "model": model, "test": test, **row})
    return rows


def test_the_plan_judges_every_claim_at_the_plans_seed_count():
    judged = crowd_study.judge(synthetic_rows(aware_rises=True, aware_safer=True))
    assert [j["id"] for j in judged] == [c["id"] for c in crowd_study.PLAN["claims"]]
    assert all(j["n"] == 12 and j["verdict"] == "PASS" for j in judged), [(j["id"], j["verdict"]) for j in judged]
    # The rises read the aware model: flat aware variances fail them, though the unaware rows are the same.
    # Aware colliding more fails every "fewer" claim; the "similar" ones still pass.
    judged = {j["id"]: j["verdict"] for j in crowd_study.judge(synthetic_rows(aware_rises=False, aware_safer=False))}
    assert {v for k, v in judged.items() if k.startswith(("rise_", "fewer_"))} == {"FAIL"}
    assert judged["similar_clean"] == judged["similar_dropped"] == "PASS"
    # A difference beyond the margin fails "similar".
    rows = synthetic_rows(aware_rises=True, aware_safer=True)
    for row in rows:
        if row["test"] == "clean" and row["model"] == "aware":
            row["collision_rate"] = 0.15
    assert {j["id"]: j["verdict"] for j in crowd_study.judge(rows)}["similar_clean"] == "FAIL"
    few = crowd_study.judge([r for r in rows if r["seed"] < crowd_study.PLAN["min_seeds"] - 1])
    assert {j["verdict"] for j in few} == {"no verdict"}
