"""Malformed input at every entry point: a clear error naming the bad value, and nothing written.

One table, four kinds of entry point:

- ``sweep``: overrides of ``python -m pipelines.sweep`` (exit code 2 and one ``error:`` paragraph);
- ``reproduce``: arguments of ``python -m pipelines.reproduce`` (exit code 2);
- ``env``: the environments' constructors, ``reset(options=...)`` and ``step``;
- ``library``: the library's config dataclasses and training calls.

Every case runs with the working directory in an empty temp folder, its stores
(cache, tracking, artifacts, --out) pointed there, and checks afterwards that the
folder is still empty, that the checkout gained no file and that no folder
appeared outside the project.
"""

import re
import shutil
import tempfile
import uuid
from pathlib import Path

import numpy as np
import pytest
import torch

from pipelines import reproduce, sweep
from pipelines.config import ROOT, ConfigError, check_output_location, check_output_locations, compose_config
from safenav.ensemble import EnsembleConfig, LSTMEnsemble
from safenav.envs import PedestrianAvoidanceEnv, PedestrianAvoidanceVectorEnv
from safenav.mpc import CostWeights, LinearSchedule
from safenav.novelty import ObservationCorruption
from safenav.sim import EnvConfig
from safenav.training import ExperienceSet, TrainConfig, train_members

NAN, INF = float("nan"), float("inf")
BUDGETS = r"\['paper', 'quick', 'smoke'\]"
OUTSIDE_HINT = r"lies outside the project \(.+\) and the temp folder \(.+\); .*paths\.allow_external=true"


def store_overrides(tmp: Path) -> list[str]:
    return [
        f"paths.cache={tmp / 'cache'}",
        f"tracking.uri=sqlite:///{tmp / 'mlruns' / 'mlflow.db'}",
        f"tracking.artifact_root={tmp / 'mlruns' / 'artifacts'}",
        "budget=smoke",
        "progress=false",
    ]


def _step(env, action) -> None:
    env.reset(seed=0)
    env.step(action)


def _train_on_nothing() -> None:
    config = EnsembleConfig(num_members=2, hidden_size=4, num_dropout_samples=2)
    ensemble = LSTMEnsemble(config)
    train_members(ensemble, torch.optim.Adam(ensemble.parameters()), ExperienceSet(config), TrainConfig(),
                  np.random.default_rng(0), torch.Generator())  # fmt: skip


def case(kind: str, payload, pattern: str, label: str):
    return pytest.param(kind, payload, pattern, id=f"{kind}:{label}")


# sweep/reproduce payloads are argument lists; "{tmp}" and "{outside}" are filled in per test.
CASES = [
    # --- sweep: unknown choices and keys
    case("sweep", ["model=nope"], r"Could not find 'model/nope'\. Valid options for 'model': aware, unaware\.", "unknown-model"),
    case("sweep", ["pedestrian=nope"], r"'pedestrian/nope'\. Valid options for 'pedestrian': ga3c, labrvo, noncooperative, rvo, static", "unknown-pedestrian"),
    case("sweep", ["model=aware,nope"], r"'model/nope'\. Valid options for 'model': aware, unaware", "unknown-model-in-sweep-axis"),
    case("sweep", ["+scenario=bogus"], r"'scenario/bogus'\. Valid options for 'scenario': all, dropped, mask_pos, mask_vel, noise, train", "unknown-scenario"),
    case("sweep", ["env.nonsense=1"], r"'env' has no key 'nonsense'\. Keys that exist in 'env': crossing_angle, .*\bdt\b.*timing_jitter", "unknown-key"),
    # --- sweep: wrong types
    case("sweep", ["seed=abc"], r"seed must be an integer >= 0, got 'abc'", "seed-not-a-number"),
    case("sweep", ["env.dt=fast"], r"dt must be a finite number > 0, got 'fast'", "dt-not-a-number"),
    case("sweep", ["env.dt=true"], r"dt must be a finite number > 0, got True", "dt-a-bool"),
    case("sweep", ["n_jobs=1.5"], r"n_jobs must be a non-zero integer \(-1: all cores\), got 1\.5", "n_jobs-a-float"),
    case("sweep", ["mpc.eval_lambda_var=abc"], r"mpc\.eval_lambda_var must be a finite number, got 'abc'", "eval-lambda-not-a-number"),
    case("sweep", ["train.class_balance=3"], r"class_balance must be true or false, got 3", "class-balance-not-a-bool"),
    # --- sweep: out of range
    case("sweep", ["seed=-1"], r"seed must be an integer >= 0, got -1", "negative-seed"),
    case("sweep", ["model.ensemble.keep_prob=1.5"], r"keep_prob must lie in \(0, 1\] \(1 = no dropout\), got 1\.5", "keep-prob-above-1"),
    case("sweep", ["model.ensemble.keep_prob=0"], r"keep_prob must lie in \(0, 1\] \(1 = no dropout\), got 0\b", "keep-prob-0"),
    case("sweep", ["model.ensemble.num_members=0"], r"num_members must be an integer >= 1, got 0", "no-members"),
    case("sweep", ["budget.eval_episodes=0"], r"budget\.eval_episodes must be an integer >= 1, got 0", "no-eval-episodes"),
    case("sweep", ["env.dt=-0.1"], r"dt must be a finite number > 0, got -0\.1", "negative-dt"),
    # --- sweep: NaN and inf
    case("sweep", ["env.dt=nan"], r"dt must be a finite number > 0, got nan", "dt-nan"),
    case("sweep", ["mpc.lambda_coll=inf"], r"lambda_coll must be a finite number, got inf", "lambda-coll-inf"),
    case("sweep", ["env.robot_speed=inf"], r"robot_speed must be a finite number > 0, got inf", "robot-speed-inf"),
    case("sweep", ["mpc.lambda_var_start=nan"], r"lambda_var_start must be a finite number, got nan", "lambda-var-start-nan"),
    # --- sweep: the side studies' groups (task, layout, novelty_1d)
    case("sweep", ["task=bogus"], r"unknown task 'bogus'; valid: navigation, novelty_1d", "unknown-task"),
    case("sweep", ["layout=bogus"], r"Could not find 'layout/bogus'\. Valid options for 'layout': challenging, easy, random", "unknown-layout"),
    case("sweep", ["layout=easy", "+layout.options.bogus=1"], r"unknown reset option\(s\) \['bogus'\]; valid keys: \[", "unknown-layout-option"),
    case("sweep", ["layout=easy", "layout.options.robot_goal=[1]"], r"reset option 'robot_goal' must have shape \(2,\)", "layout-goal-wrong-shape"),
    case("sweep", ["task=novelty_1d", "novelty_1d.steps=0"], r"novelty_1d\.steps must be an integer >= 1, got 0", "novelty-no-steps"),
    # --- sweep: an empty sweep, outputs outside the project, foreign _target_
    case("sweep", ["seed=range(0)"], r"the sweep is empty: seed=range\(0\) gives no values.*e\.g\. seed=range\(3\)", "empty-sweep"),
    case("sweep", ["paths.cache={outside}/cache"], r"the cache location '{outside}/cache' " + OUTSIDE_HINT, "cache-outside"),
    # The cache is in {tmp} and valid: it must not be created before the artifact root is refused.
    case("sweep", ["tracking.artifact_root={outside}/artifacts"], r"the MLflow artifact location '{outside}/artifacts' " + OUTSIDE_HINT, "artifacts-outside"),
    case("sweep", ["tracking.uri=sqlite:///{outside}/mlflow.db"], r"the tracking location '{outside}' " + OUTSIDE_HINT, "tracking-outside"),
    case("sweep", ["paths.allow_external=maybe"], r"paths\.allow_external must be true or false, got 'maybe'", "allow-external-not-a-bool"),
    case("sweep", ["tracking.lock_timeout_s=-1"], r"tracking\.lock_timeout_s must be a number of seconds >= 0, got -1", "negative-lock-timeout"),
    case("sweep", ["launcher=dask"], r"launcher=dask needs the scheduler's address as launcher\.address=tcp://HOST:PORT, got None", "dask-without-address"),
    case("sweep", ["launcher=dask", "launcher.address=tcp://10.1.2.3:8786"], r"the Dask scheduler tcp://10\.1\.2\.3:8786 is on another host, but the tracking store 'sqlite:///.*' is a local file", "remote-dask-with-sqlite"),
    case("sweep", ["launcher=slurm"], r"Could not find 'launcher/slurm'\. Valid options for 'launcher': dask, local", "unknown-launcher"),
    case("sweep", ["+env._target_=os.system"], r"env\._target_='os\.system' names a callable outside the project; a _target_ must start with 'safenav\.' or 'pipelines\.'", "foreign-target"),
    # --- reproduce
    case("reproduce", ["--budget", "huge"], r"^error: unknown budget 'huge'; valid: " + BUDGETS, "unknown-budget"),
    case("reproduce", ["--seeds", "1"], r"^error: --seeds must be at least 2 .*got 1$", "one-seed"),
    case("reproduce", ["--seeds", "0"], r"^error: --seeds must be at least 2 .*got 0$", "no-seeds"),
    case("reproduce", ["--seeds", "abc"], r"error: argument --seeds: invalid int value: 'abc'", "seeds-not-a-number"),
    case("reproduce", ["--out", "{outside}/results"], r"^error: the --out location '{outside}/results' " + OUTSIDE_HINT, "out-outside"),
    case("reproduce", ["--n-jobs", "0"], r"^error: n_jobs must be a non-zero integer \(-1: all cores\), got 0", "no-workers"),
    # Only the third study (novelty_1d) reads this key: the first two must not have created anything yet.
    case("reproduce", ["novelty_1d.steps=0"], r"^error: novelty_1d\.steps must be an integer >= 1, got 0$", "bad-override-of-a-later-study"),
    case("reproduce", ["model.ensemble.keep_prob=2"], r"^error: keep_prob must lie in \(0, 1\] .*got 2$", "bad-extra-override"),
    # --- environments
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"robot_pos": (0.0, 0.0)}),
         r"unknown reset option\(s\) \['robot_pos'\]; valid keys: \['robot_position', .*'pedestrian_speed'\]", "unknown-option"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"robot_position": (NAN, 0.0)}),
         r"reset option 'robot_position' must be finite, got \(nan, 0\.0\)", "position-nan"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"pedestrian_goal": (1.0, -INF)}),
         r"reset option 'pedestrian_goal' must be finite, got \(1\.0, -inf\)", "goal-inf"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"robot_goal": (1.0, 2.0, 3.0)}),
         r"reset option 'robot_goal' must have shape \(2,\), got \(3,\)", "wrong-shape"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"robot_heading": "north"}),
         r"reset option 'robot_heading' must be numeric, got 'north'", "non-numeric"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"pedestrian_speed": True}),
         r"reset option 'pedestrian_speed' must be numeric, got True", "bool-option"),
    case("env", lambda: PedestrianAvoidanceEnv().reset(options={"robot_radius": 0.0}),
         r"reset option 'robot_radius' must be > 0, got 0\.0", "zero-radius"),
    case("env", lambda: PedestrianAvoidanceVectorEnv(3).reset(options={"robot_pos": [0.0, 0.0]}),
         r"unknown reset option\(s\) \['robot_pos'\]; valid keys: \['robot_position'", "vector-unknown-option"),
    case("env", lambda: PedestrianAvoidanceVectorEnv(2).reset(options={"robot_position": [[0.0, 0.0], [INF, 0.0]]}),
         r"reset option 'robot_position' must be finite, got .*inf", "vector-position-inf"),
    case("env", lambda: PedestrianAvoidanceVectorEnv(3).reset(options={"robot_position": [[0.0, 0.0], [1.0]]}),
         r"reset option 'robot_position' must have shape \(2,\) or \(3, 2\), got \[\[0\.0, 0\.0\], \[1\.0\]\]", "vector-ragged"),
    case("env", lambda: PedestrianAvoidanceVectorEnv(3).reset(options={"robot_position": [[0.0, 0.0], [1.0, 1.0]]}),
         r"reset option 'robot_position' has 2 rows, expected 3 \(one per sub-env\)", "vector-wrong-rows"),
    case("env", lambda: _step(PedestrianAvoidanceEnv(), 11), r"action must be an integer in \[0, 11\), got 11", "action-out-of-range"),
    case("env", lambda: _step(PedestrianAvoidanceVectorEnv(2), [0, -1]), r"actions must lie in \[0, 11\), got \[0, -1\]", "vector-action-out-of-range"),
    case("env", lambda: PedestrianAvoidanceEnv(dt=NAN), r"dt must be a finite number > 0, got nan", "constructor-dt-nan"),
    case("env", lambda: PedestrianAvoidanceVectorEnv(2, speed=1.0),
         r"unknown environment argument\(s\) \['speed'\]; valid: \['crossing_angle', .*'robot_speed'", "constructor-unknown-argument"),
    # --- library
    case("library", lambda: EnsembleConfig(keep_prob=1.5), r"keep_prob must lie in \(0, 1\] .*got 1\.5", "keep-prob-above-1"),
    case("library", lambda: EnsembleConfig(keep_prob=NAN), r"keep_prob must lie in \(0, 1\] .*got nan", "keep-prob-nan"),
    case("library", lambda: EnsembleConfig(keep_prob=True), r"keep_prob must lie in \(0, 1\] .*got True", "keep-prob-bool"),
    case("library", lambda: EnsembleConfig(num_members=0), r"num_members must be an integer >= 1, got 0", "no-members"),
    case("library", lambda: TrainConfig(learning_rate=NAN), r"learning_rate must be > 0 and finite, got nan", "learning-rate-nan"),
    case("library", lambda: TrainConfig(learning_rate="fast"), r"learning_rate must be > 0 and finite, got 'fast'", "learning-rate-str"),
    case("library", lambda: TrainConfig(label="nope"), r"unknown label 'nope'; valid: \['episode', 'horizon'\]", "unknown-label"),
    case("library", lambda: TrainConfig(lambda_var_end=NAN), r"lambda_var_end must be a finite number, got nan", "lambda-var-end-nan"),
    case("library", lambda: CostWeights(lambda_var=INF), r"lambda_var must be a finite number, got inf", "cost-weight-inf"),
    case("library", lambda: LinearSchedule(num_cycles=0), r"schedule num_cycles must be an integer >= 1, got 0", "schedule-no-cycles"),
    case("library", lambda: LinearSchedule(start="low"), r"schedule start must be a finite number, got 'low'", "schedule-start-str"),
    case("library", lambda: ObservationCorruption(position_noise_std=NAN),
         r"position_noise_std must be a finite number >= 0, got nan", "noise-std-nan"),
    case("library", lambda: ObservationCorruption(velocity_noise_std=-0.1),
         r"velocity_noise_std must be a finite number >= 0, got -0\.1", "noise-std-negative"),
    case("library", lambda: ObservationCorruption(drop_prob=1.5), r"drop_prob must lie in \[0, 1\], got 1\.5", "drop-prob-above-1"),
    case("library", lambda: EnvConfig(dt=NAN), r"dt must be a finite number > 0, got nan", "env-dt-nan"),
    case("library", lambda: EnvConfig(pedestrian="nope"),
         r"unknown pedestrian policy 'nope'; valid choices: \['ga3c', 'labrvo', 'noncooperative', 'rvo', 'static'\]", "unknown-pedestrian"),
    case("library", _train_on_nothing, r"the experience set is empty: add episodes \(ExperienceSet\.add\) before training", "train-on-empty-set"),
]  # fmt: skip


def _outside_base() -> Path | None:
    """An existing folder outside both the project and the temp folder (where outputs are refused)."""
    allowed = (ROOT.resolve(), Path(tempfile.gettempdir()).resolve())
    for base in (Path("/etc"), Path.home(), Path("/var/tmp"), ROOT.parent):
        resolved = base.resolve()
        if resolved.is_dir() and not any(resolved.is_relative_to(a) or a.is_relative_to(resolved) for a in allowed):
            return resolved
    return None


@pytest.fixture
def outside():
    base = _outside_base()
    if base is None:
        pytest.skip("no folder outside the project and the temp folder to point at")
    path = base / f"safenav-bad-input-{uuid.uuid4().hex[:8]}"
    yield path
    if path.exists():  # the check under test failed; do not leave the mess behind
        shutil.rmtree(path)


def _checkout_entries() -> set[str]:
    """The checkout's top level, and the contents of its default cache and tracking folders."""
    entries = {p.name for p in ROOT.iterdir()}
    for folder in ("cache", "mlruns"):
        if (ROOT / folder).is_dir():
            entries |= {f"{folder}/{p.name}" for p in (ROOT / folder).iterdir()}
    return entries


def _fill(args: list[str], tmp: Path, outside: Path) -> list[str]:
    return [a.replace("{tmp}", str(tmp)).replace("{outside}", str(outside)) for a in args]


def _run_cli(main, args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as exit_:  # argparse's own errors
        return exit_.code


@pytest.mark.parametrize("kind, payload, pattern", CASES)
def test_bad_input_is_refused_clearly_and_writes_nothing(kind, payload, pattern, tmp_path, outside, capsys,
                                                         monkeypatch):  # fmt: skip
    monkeypatch.chdir(tmp_path)  # anything written relative to the working directory would show up here
    before = _checkout_entries()
    pattern = pattern.replace("{outside}", re.escape(str(outside)))
    if kind in ("sweep", "reproduce"):
        if kind == "sweep":
            code = _run_cli(sweep.main, [*store_overrides(tmp_path), *_fill(payload, tmp_path, outside)])
        else:
            args = ["--budget", "smoke", "--seeds", "2", "--out", str(tmp_path / "results"),
                    *_fill(payload, tmp_path, outside), *store_overrides(tmp_path)]  # fmt: skip
            code = _run_cli(reproduce.main, args)
        captured = capsys.readouterr()
        assert code == 2, captured.err
        err = captured.err.rstrip("\n")
        if not (kind == "reproduce" and err.startswith("usage:")):  # argparse's own errors follow its usage line
            assert err.startswith("error: ") and "\n" not in err, captured.err  # one paragraph
        assert re.search(pattern, err, flags=re.MULTILINE), err
        assert captured.out == ""
    else:
        with pytest.raises(ValueError) as info:
            payload()
        assert re.search(pattern, str(info.value)), str(info.value)
    assert sorted(tmp_path.iterdir()) == []  # nothing written, not even an empty folder
    assert not outside.exists()
    assert _checkout_entries() <= before


def test_the_table_covers_every_kind():
    kinds = [p.values[0] for p in CASES]
    assert len(CASES) >= 24 and all(kinds.count(k) >= 4 for k in ("sweep", "reproduce", "env", "library"))


def test_outputs_outside_are_allowed_on_request(tmp_path, outside):
    cfg = compose_config([f"paths.cache={outside}/cache", f"tracking.artifact_root={tmp_path}/art"])
    with pytest.raises(ConfigError, match="paths.allow_external=true"):
        check_output_locations(cfg)
    cfg = compose_config([f"paths.cache={outside}/cache", "paths.allow_external=true"])
    check_output_locations(cfg)  # any location once allowed
    check_output_location(outside, "cache", allow_external=True)
    assert not outside.exists()  # checking creates nothing


def test_default_and_temp_locations_are_allowed(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    check_output_locations(compose_config([]))  # the checkout's own cache/, mlruns/
    check_output_location(tmp_path / "cache", "cache")
    assert not (tmp_path / "cache").exists()
