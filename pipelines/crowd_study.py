"""The crowd study: the paper's claims with 5 pedestrians, on held-out seeds, and the agent on CrowdNav's protocol.

    python -m pipelines.crowd_study [--budget paper|quick|smoke] [--seeds 12] [--episodes 200] [--cases 500]
        [--size 40x256x100] [--jobs 2] [--out results/crowd] [--cache cache/crowd_study] [--no-mlflow]
    python -m pipelines.crowd_study --plan [--out results/crowd]      # writes PLAN.md only

The agent is the design :mod:`pipelines.crowd_designs` chose on the tuning seeds 100-102
(``results/diagnosis/crowd/designs.md``): the set-input estimator ``deepset``, trained in crowds of 5 ``labrvo``
pedestrians (half the episodes in the environment's crowd, CrowdNav's circle crossing around the robot's path, half
in CrowdNav's square crossing carried into that geometry: :func:`pipelines.crowd_common.crowd_episodes`) at the
chosen settings (dt = 0.2 s, the horizon label, lambda_v from -500 to 200; 40 cycles x 256 episodes x 100 training steps). Per
held-out seed ``0 .. --seeds - 1`` an aware session and an unaware one (lambda_v = 0 throughout) are trained,
each cached under ``--cache`` by its configuration and the hash of :data:`SESSION_FILES`. Then, on the same episodes
for both models (env seed ``20000 + seed``, ``--episodes`` per condition, circle and square crossings as in
training):

- **Crowd Table 1 and collisions** (:data:`CONDITIONS`): clean observations; the paper's four conditions on every
  pedestrian's slot (noise, dropped, masked velocity, masked position; each slot drawn on its own); and each of
  them on the nearest pedestrian's slot only (``one_*``), a fault of the track the robot most needs. On policy:
  the mean summed variance (Table 1's number), collisions, goals and times of both models; fixed-state: the
  aware model's summed variance on its clean states and the same states corrupted (AUROC, ratio).
- **Behaviour shifts** (:data:`SHIFTS`): clean observations, 2 of the 5 pedestrians non-cooperative, static or
  GA3C-CADRL: the summed variance and collisions of both models.
- **The CrowdNav table**: both models drive CrowdNav's ``--cases`` fixed test cases of the circle and square
  crossings, invisible and visible robot, with 5 and 10 humans (:class:`~safenav.agent.crowdnav_agent.EnsembleRobot`;
  the set encoder takes any crowd size), beside the goal-seeker, the ORCA robot and GA3C-CADRL. Success,
  collision, timeout, time, discomfort, separation and path length (:func:`~safenav.env.crowd_metrics.summarize`).
  The protocol's geometry (dt 0.25 s, radii 0.3 m, CrowdNav's ORCA humans) is not the training environment's.
- **Figures**: ``collisions.png`` (collisions per condition, both models) and ``crossing.png`` (one circle
  crossing per robot, side by side).

The claims are judged by the plan of :data:`PLAN` (``PLAN.md``, written and committed before the held-out run):
per-seed paired statistics, the one-sided sign-flip test, Holm over the family, TOST for "similar".

Writes into ``--out``: ``PLAN.md``, ``runs.csv`` (one row per seed, model and condition or shift),
``detection.csv``, ``claims.md``, ``table1.md``, ``crowdnav.csv``, ``crowdnav.md``, the figures, and the
folder's ``provenance.json`` (this study's entry beside ``pipelines.crowd_baselines``'s), and logs one MLflow run
per seed and model (experiment ``crowd_study``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipelines.crowd_common import (
    LAMBDA_END,
    SQUARE_SHARE,
    GoalSeeker,
    corrupt_nearest,
    crowd_fixed_state,
    env_config,
    estimator_config,
    seeded_agent,
    train_config,
    train_crowd_session,
)
from pipelines.crowd_designs import _positive
from pipelines.planning.config import ROOT
from safenav.agent.crowdnav_agent import EnsembleRobot
from safenav.agent.estimator import load_estimator, save_estimator
from safenav.agent.estimators.deepset import DeepSetEnsemble
from safenav.agent.mpc import CostWeights
from safenav.agent.policy import EnsembleAgent
from safenav.env.crowd_metrics import summarize
from safenav.env.crowdnav import get_scenario, run_cases
from safenav.env.layouts import layout_options
from safenav.env.novelty import NOVEL_CONDITIONS, ObservationCorruption
from safenav.env.sim import obs_dim
from safenav.training import EpisodeBatch, rollout

EXPERIMENT = "crowd_study"
#: The first tuning seed (pipelines.crowd_designs): held-out seeds stay below it.
TUNING_START = 100
DESIGN = "deepset"
CROWD = 5
MODELS = ("aware", "unaware")
SIZE = (40, 256, 100)  #: cycles x episodes x training steps: the chosen size, as crowd_designs ran
NOVEL = ("noise", "dropped", "mask_vel", "mask_pos")
#: condition -> (corruption, which slots): every pedestrian's, or the nearest one's only
CONDITIONS: dict[str, tuple[ObservationCorruption, str]] = {
    "clean": (NOVEL_CONDITIONS["clean"], "all"),
    **{c: (NOVEL_CONDITIONS[c], "all") for c in NOVEL},
    **{f"one_{c}": (NOVEL_CONDITIONS[c], "nearest") for c in NOVEL},
}
#: shift -> the crowd's pedestrian policies (clean observations)
SHIFTS: dict[str, tuple[str, ...]] = {
    "noncooperative": ("labrvo",) * 3 + ("noncooperative",) * 2,
    "static": ("labrvo",) * 3 + ("static",) * 2,
    "ga3c": ("labrvo",) * 3 + ("ga3c",) * 2,
}
CROWDNAV_SCENARIOS = ("circle_crossing", "circle_crossing_visible", "square_crossing", "square_crossing_visible")
CROWDNAV_SIZES = (5, 10)
BASELINES = ("goal_seeker", "orca", "ga3c")
#: What a session's weights depend on: the whole library and the crowd agent's settings (pipelines.crowd_common; a
#: session's cache key hashes these, so a change of the evaluation, the tables or the commands' argument handling
#: trains nothing again).
SESSION_FILES = (
    "pipelines/crowd_common.py",
    *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "safenav").rglob("*.py")),
)
#: What the study's numbers depend on (its job code, in provenance.json and the tables).
CODE_FILES = ("pipelines/crowd_study.py", "pipelines/reporting/statistics.py", *SESSION_FILES)

#: The crowd plan, fixed before the held-out run (PLAN.md renders it). A claim's statistic is per seed; its
#: test is the one-sided sign-flip test of the mean (exact), "similar" claims by TOST within the margin;
#: Holm's correction over the whole family at alpha.
PLAN: dict[str, Any] = {
    "alpha": 0.05,
    "held_out_seeds": 12,
    "min_seeds": 9,
    "claims": [
        *(
            {
                "id": f"rise_{c}",
                "claim": f"{c} on every pedestrian raises the summed variance over clean observations (Table 1)",
                "statistic": f"log(aware/{c} / aware/clean) of the on-policy mean summed variance",
                "alternative": "greater",
            }
            for c in NOVEL
        ),
        *(
            {
                "id": f"rise_one_{c}",
                "claim": f"{c} on the nearest pedestrian only raises the summed variance over clean observations",
                "statistic": f"log(aware/one_{c} / aware/clean) of the on-policy mean summed variance",
                "alternative": "greater",
            }
            for c in NOVEL
        ),
        *(
            {
                "id": f"fewer_{c}",
                "claim": f"aware collides less than unaware under {c} on every pedestrian (Fig. 5)",
                "statistic": f"aware/{c} - unaware/{c} of the collision rate",
                "alternative": "less",
            }
            for c in ("noise", "mask_vel", "mask_pos")
        ),
        *(
            {
                "id": f"similar_{c}",
                "claim": f"aware and unaware collide similarly under {c} (Fig. 5)",
                "statistic": f"aware/{c} - unaware/{c} of the collision rate",
                "alternative": "equivalent",
                "margin": 0.02,
            }
            for c in ("clean", "dropped")
        ),
    ],
}
SIGN_FLIP = {"exact_up_to": 40, "n_resamples": 200_000, "seed": 2019}


# -- training, cached ---------------------------------------------------------------------------------------
def code_hash(files: tuple[str, ...] = CODE_FILES) -> str:
    from pipelines.reporting.provenance import files_version  # deferred: loads every job kind

    return files_version(files)


def session_key(seed: int, model: str, code: str) -> str:
    payload = {"seed": seed, "model": model, "design": DESIGN, "crowd": CROWD, "size": SIZE, "code": code}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def trained(seed: int, model: str, cache: Path, code: str, size: tuple[int, int, int]) -> dict[str, Any]:
    """The session's estimator (the bytes of :func:`~safenav.agent.estimator.save_estimator`) and summary, from the
    cache (``<key>.pt`` and ``<key>.json``) or trained now (one thread). ``code`` hashes :data:`SESSION_FILES`."""
    torch.set_num_threads(1)
    stem = cache / f"{session_key(seed, model, code)}-{'x'.join(map(str, size))}"
    weights, summary = stem.with_suffix(".pt"), stem.with_suffix(".json")
    if weights.is_file() and summary.is_file():
        return {**json.loads(summary.read_text()), "estimator": weights.read_bytes(), "cached": True}
    started = time.perf_counter()
    result = train_crowd_session(seed, env_config(CROWD), estimator_config(DESIGN, CROWD), train_config(model, *size))
    buffer = io.BytesIO()
    save_estimator(result.ensemble, buffer)
    entry = {"seed": seed, "model": model, "seconds": time.perf_counter() - started, "last_cycle": result.cycles[-1]}
    cache.mkdir(parents=True, exist_ok=True)
    for path, data in ((weights, buffer.getvalue()), (summary, json.dumps(entry).encode())):
        tmp = path.with_suffix(f"{path.suffix}.tmp{os.getpid()}")
        tmp.write_bytes(data)
        os.replace(tmp, path)  # the summary last: a key with both files is a finished session
    return {**entry, "estimator": buffer.getvalue(), "cached": False}


def estimator_for(entry: dict[str, Any], humans: int = CROWD) -> DeepSetEnsemble:
    """The session's estimator over ``humans`` pedestrians (the set encoder's weights do not depend on N)."""
    base = load_estimator(entry["estimator"])
    if humans == base.config.num_pedestrians:
        return base.eval()
    wider = DeepSetEnsemble(dataclasses.replace(base.config, obs_dim=obs_dim(humans)))
    wider.load_state_dict(base.state_dict())
    return wider.eval()


# -- evaluation ----------------------------------------------------------------------------------------------
class NearestCorrupted:
    """An agent whose observations have the nearest pedestrian's slot corrupted (the env stays clean).

    Each step draws the corruption of every episode, running or not, so episode i's draws at step t are the same
    for every agent that meets those episodes (the aware and unaware models stay paired draw for draw)."""

    def __init__(self, agent: EnsembleAgent, corruption: ObservationCorruption, seed: int) -> None:
        self.agent, self.weights, self.corruption = agent, agent.weights, corruption
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5AFE, 0x0E]))
        self._seen: np.ndarray | None = None

    def reset(self, rows=None) -> None:
        self.agent.reset(rows)

    def act(self, obs, rows=None):
        every = np.zeros((self.agent.history.shape[0], obs.shape[1]), dtype=np.float32)
        picked = slice(None) if rows is None else rows
        every[picked] = obs
        self._seen = corrupt_nearest(every, self.corruption, self.rng)[picked]
        return self.agent.act(self._seen, rows)

    def record(self, obs, actions, rows=None) -> None:
        self.agent.record(self._seen, actions, rows)


def drive(estimator, model: str, env, options: dict, episodes: int, seed: int, condition: str | None) -> EpisodeBatch:
    """One model over ``episodes`` crowd episodes, the reset ``options`` of :func:`~safenav.env.layouts.layout_options`
    (the same for every model that meets them)."""
    weights = CostWeights(LAMBDA_END if model == "aware" else 0.0)
    agent = seeded_agent(estimator, weights, episodes, seed, env.robot_speed, env.dt)
    corruption, scope = CONDITIONS[condition or "clean"]
    if model == "goal_seeker":
        driver, corruption = GoalSeeker(agent), None
    elif scope == "nearest":
        driver, corruption = NearestCorrupted(agent, corruption, seed), None
    else:
        driver = agent
    return rollout(driver, env, episodes, seed=seed, corruption=corruption, options=options)


def evaluate_seed(seed: int, entries: dict[str, dict], episodes: int, cases: int) -> dict[str, Any]:
    """Every condition, shift and CrowdNav scenario for one seed's two models."""
    torch.set_num_threads(1)
    env, env_seed = env_config(CROWD), 20_000 + seed
    # Each crowd's episodes (crowd_episodes' draw: reset options, and which are square crossings), drawn once for
    # every model and condition that meets them; a shift's crowd draws its own (a static member draws more).
    crowds = {"clean": env, **{shift: dataclasses.replace(env, pedestrian=names) for shift, names in SHIFTS.items()}}
    drawn = {name: layout_options(crowd, episodes, env_seed, SQUARE_SHARE) for name, crowd in crowds.items()}
    rows, collisions, crowdnav, batches = [], {}, [], {}
    for model in MODELS:
        estimator = estimator_for(entries[model])
        for condition in CONDITIONS:
            batch = drive(estimator, model, env, drawn["clean"][0], episodes, env_seed, condition)
            batches[model, condition] = batch
            rows.append({"seed": seed, "model": model, "test": condition, "kind": "condition", **batch.metrics()})
            collisions[model, condition] = batch.collision.copy()
        for shift in SHIFTS:
            batch = drive(estimator, model, crowds[shift], drawn[shift][0], episodes, env_seed, None)
            rows.append({"seed": seed, "model": model, "test": shift, "kind": "shift", **batch.metrics()})
            collisions[model, shift] = batch.collision.copy()
        for humans in CROWDNAV_SIZES:
            wide = estimator_for(entries[model], humans)
            for name in CROWDNAV_SCENARIOS:
                sc = dataclasses.replace(get_scenario(name), num_humans=humans)
                weights = CostWeights(LAMBDA_END if model == "aware" else 0.0)
                agent = seeded_agent(wide, weights, cases, env_seed, sc.robot_v_pref, sc.dt)
                run = run_cases(sc, EnsembleRobot(agent, model), cases)
                metrics = summarize(run.records, sc.time_limit, sc.dt)
                crowdnav.append(
                    {
                        "seed": seed,
                        "policy": model,
                        "scenario": name,
                        "humans": humans,
                        **metrics,
                        "_records": run.records,
                    }
                )
    novel = {name: scoped for name, scoped in CONDITIONS.items() if name != "clean"}
    aware = estimator_for(entries["aware"])
    found = crowd_fixed_state(aware, batches["aware", "clean"], env_seed, novel)
    detection = [
        {"seed": seed, "test": c, "auroc": r.auroc, "ratio": r.ratio, "clean_sum_var": float(r.clean.mean())}
        for c, r in found.items()
    ]
    goal_seeker = drive(aware, "goal_seeker", env, drawn["clean"][0], episodes, env_seed, None)
    rows.append({"seed": seed, "model": "goal_seeker", "test": "clean", "kind": "condition", **goal_seeker.metrics()})
    square = {test: drawn[test if test in SHIFTS else "clean"][1] for test in [*CONDITIONS, *SHIFTS]}
    return {
        "seed": seed,
        "rows": rows,
        "detection": detection,
        "crowdnav": crowdnav,
        "collisions": collisions,
        "square": square,
    }


def baseline_rows(cases: int) -> list[dict[str, Any]]:
    """The field's robots on the same cases (deterministic: no seed)."""
    from safenav.agent.robot_policies import make_robot_policy

    torch.set_num_threads(1)
    out = []
    for name in BASELINES:
        policy = make_robot_policy(name)
        for humans in CROWDNAV_SIZES:
            for scenario in CROWDNAV_SCENARIOS:
                sc = dataclasses.replace(get_scenario(scenario), num_humans=humans)
                run = run_cases(sc, policy, cases)
                metrics = summarize(run.records, sc.time_limit, sc.dt)
                out.append({"seed": "none", "policy": name, "scenario": scenario, "humans": humans, **metrics})
    return out


def pooled(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each model's CrowdNav metrics over the episodes of all its seeds (``seed`` = ``all``): a mean over seeds of
    per-seed times would count a seed without a success at the time limit."""
    out = []
    for humans in CROWDNAV_SIZES:
        for scenario in CROWDNAV_SCENARIOS:
            sc = get_scenario(scenario)
            for model in MODELS:
                records = [
                    e
                    for r in rows
                    if (r["policy"], r["scenario"], r["humans"]) == (model, scenario, humans)
                    for e in r["_records"]
                ]
                if records:
                    metrics = summarize(records, sc.time_limit, sc.dt)
                    out.append({"seed": "all", "policy": model, "scenario": scenario, "humans": humans, **metrics})
    return out


# -- the plan's judgement ----------------------------------------------------------------------------------
def per_seed(rows: list[dict], model: str, test: str, key: str) -> dict[int, float]:
    return {r["seed"]: r[key] for r in rows if r["model"] == model and r["test"] == test}


def claim_statistic(claim: dict, rows: list[dict]) -> np.ndarray:
    """The claim's per-seed statistic over the seeds with both sides (a log ratio needs both variances > 0;
    ``n`` in claims.md counts the seeds kept)."""
    cid = claim["id"]
    if cid.startswith("rise_"):
        test = cid.removeprefix("rise_")
        novel, clean = (
            per_seed(rows, "aware", test, "uncertainty_sum_var"),
            per_seed(rows, "aware", "clean", "uncertainty_sum_var"),
        )
        return np.array(
            [math.log(novel[s] / clean[s]) for s in sorted(novel) if s in clean and clean[s] > 0 and novel[s] > 0]
        )
    test = cid.split("_", 1)[1]
    aware, unaware = per_seed(rows, "aware", test, "collision_rate"), per_seed(rows, "unaware", test, "collision_rate")
    return np.array([aware[s] - unaware[s] for s in sorted(aware) if s in unaware])


def judge(rows: list[dict]) -> list[dict[str, Any]]:
    from pipelines.reporting.statistics import bootstrap_ci, holm, sign_flip_test, tost

    judged = []
    for claim in PLAN["claims"]:
        d = claim_statistic(claim, rows)
        p = math.nan
        if len(d) >= PLAN["min_seeds"]:
            if claim["alternative"] == "equivalent":
                p = tost(d, claim["margin"], PLAN["alpha"], **SIGN_FLIP).pvalue
            else:
                p = sign_flip_test(d, claim["alternative"], **SIGN_FLIP)
        ci = bootstrap_ci(d, n_resamples=10_000, seed=2019) if len(d) >= 2 and np.ptp(d) > 0 else (math.nan, math.nan)
        judged.append({**claim, "n": len(d), "mean": float(d.mean()) if len(d) else math.nan, "ci": ci, "p": p})
    adjusted = holm([j["p"] for j in judged])
    for j, p_holm in zip(judged, adjusted, strict=True):
        j["p_holm"] = float(p_holm)
        j["verdict"] = "no verdict" if math.isnan(j["p"]) else ("PASS" if p_holm <= PLAN["alpha"] else "FAIL")
    return judged


# -- writing -----------------------------------------------------------------------------------------------
def plan_markdown() -> str:
    digest = hashlib.sha256(json.dumps(PLAN, sort_keys=True).encode()).hexdigest()[:16]
    lines = [
        "# Analysis plan of the crowd study",
        "",
        f"Plan `pipelines.crowd_study.PLAN`, sha256 `{digest}` (first 16 hex digits; `claims.md` repeats it). "
        "Written by `python -m pipelines.crowd_study --plan` and committed before the held-out run it judges. The "
        "design (`deepset`) and the settings were chosen on the tuning seeds 100-102 "
        "(`results/diagnosis/crowd/designs.md`); these seeds take no part below.",
        "",
        f"- **Seeds.** Held out: 0..{PLAN['held_out_seeds'] - 1}, one aware and one unaware session each. A claim "
        f"with fewer than {PLAN['min_seeds']} paired seeds gets no verdict: the exact sign-flip test's smallest "
        f"p-value is 2^-n, and Holm's first step over the {len(PLAN['claims'])} claims asks for p <= "
        f"{PLAN['alpha']} / {len(PLAN['claims'])} = {PLAN['alpha'] / len(PLAN['claims']):.4f} (2^-9 = 0.0020).",
        "- **Pairing.** Both models of a seed drive the same episodes (env seed 20000 + seed) under every condition, "
        "so each claim's statistic is a per-seed difference, or log ratio, of two runs of that seed.",
        "- **Test.** The paired sign-flip permutation test of the mean per-seed statistic, one-sided, exact; "
        '"similar" claims by two one-sided sign-flip tests (TOST) within the margin. Holm\'s step-down correction '
        f"over the whole family at alpha = {PLAN['alpha']}; a claim without a verdict counts as p = 1.",
        "- **Interval** shown with each estimate: BCa bootstrap over seeds, 95 %, 10,000 resamples, seed 2019; it "
        "describes, the test decides.",
        "- **Verdicts.** PASS: supported at the plan's level after the correction. FAIL: not supported (which is "
        "not evidence of the opposite).",
        "- **Power.** Not planned from the tuning seeds (3 seeds of `crowd_designs`, too few for an estimate of "
        "spread); the seed count is what the study's compute allows in `make reproduce`, and a FAIL may be "
        "a lack of power. The tuning effects (`designs.md`, deepset): aware against unaware collisions clean "
        "0.002 vs 0.025, noise 0.005 vs 0.043, masked velocity 0.018 vs 0.050, masked position 0.293 vs 0.218.",
        "",
        "| id | claim | statistic | H1 |",
        "|---|---|---|---|",
    ]
    for c in PLAN["claims"]:
        h1 = {"greater": "mean > 0", "less": "mean < 0", "equivalent": f"|mean| < {c.get('margin')}"}[c["alternative"]]
        lines.append(f"| `{c['id']}` | {c['claim']} | per seed {c['statistic']} | {h1} |")
    lines += [
        "",
        "The conditions: `noise` N(0, 0.5) on positions and velocities, `dropped` p = 0.2 (a dropped slot reads "
        "zeros, its presence flag included), `mask_vel` and `mask_pos` (zeros), each on every pedestrian's slot "
        "with its own draws, or (`one_*`) on the slot of the nearest pedestrian only.",
        "",
    ]
    return "\n".join(lines)


def _f(value: float, pattern: str = "{:.3f}") -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else pattern.format(value)


def claims_markdown(judged: list[dict], provenance_text: str) -> str:
    digest = hashlib.sha256(json.dumps(PLAN, sort_keys=True).encode()).hexdigest()[:16]
    passed = sum(j["verdict"] == "PASS" for j in judged)
    lines = [
        "# The paper's claims in crowds (held-out seeds)",
        "",
        f"Judged by the plan `PLAN.md` (sha256 `{digest}`); {provenance_text}. {passed} of {len(judged)} claims pass.",
        "",
        "| id | claim | seeds | mean | 95 % CI | p | p (Holm) | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for j in judged:
        lo, hi = j["ci"]
        lines.append(
            f"| `{j['id']}` | {j['claim']} | {j['n']} | {_f(j['mean'], '{:.4f}')} | [{_f(lo, '{:.4f}')}, {_f(hi, '{:.4f}')}] "
            f"| {_f(j['p'], '{:.3g}')} | {_f(j['p_holm'], '{:.3g}')} | {j['verdict']} |"
        )
    lines.append("")
    return "\n".join(lines)


def mean_sd(values) -> str:
    v = np.asarray(list(values), dtype=float)
    return f"{v.mean():.4f} ± {v.std(ddof=1):.4f}" if len(v) > 1 else (f"{v.mean():.4f}" if len(v) else "n/a")


def table1_markdown(rows, detection, collisions, squares, provenance_text: str, seeds: int, episodes: int) -> str:
    """Table 1 in crowds; ``collisions`` and ``squares`` (test -> which episodes are square crossings) are per
    seed."""
    from scipy.stats import binomtest

    lines = [
        "# Crowd Table 1: summed variance and collisions by condition (5 pedestrians, held-out seeds)",
        "",
        f"{provenance_text}. {seeds} seeds x {episodes} episodes per condition and model, circle and square "
        f"crossings ({SQUARE_SHARE:.0%} square, the same episodes for both models); mean ± sd over seeds. "
        "On policy: each model's own steps (Table 1's number). Fixed-state: the aware model on its clean states "
        "and the same states corrupted (the same dropout masks).",
        "",
        "| condition | sum var aware | sum var unaware | ratio aware (on policy) | fixed-state AUROC | fixed-state ratio "
        "| collision aware | collision unaware | only aware / only unaware (p) | goal aware | goal unaware |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    clean_var = np.mean(list(per_seed(rows, "aware", "clean", "uncertainty_sum_var").values()))
    for test in [*CONDITIONS, *SHIFTS]:
        va = per_seed(rows, "aware", test, "uncertainty_sum_var")
        vu = per_seed(rows, "unaware", test, "uncertainty_sum_var")
        det = [d for d in detection if d["test"] == test]
        a = np.concatenate([c["aware", test] for c in collisions])
        u = np.concatenate([c["unaware", test] for c in collisions])
        b, c = int((a & ~u).sum()), int((u & ~a).sum())
        p = binomtest(b, b + c, 0.5).pvalue if b + c else 1.0
        label = test if test in CONDITIONS else f"shift: {test}"
        lines.append(
            f"| {label} | {mean_sd(va.values())} | {mean_sd(vu.values())} | {np.mean(list(va.values())) / clean_var:.2f} "
            f"| {_f(np.mean([d['auroc'] for d in det]) if det else math.nan)} | {_f(np.mean([d['ratio'] for d in det]) if det else math.nan, '{:.2f}')} "
            f"| {a.mean():.3f} | {u.mean():.3f} | {b} / {c} ({p:.3g}) "
            f"| {np.mean(list(per_seed(rows, 'aware', test, 'goal_rate').values())):.3f} "
            f"| {np.mean(list(per_seed(rows, 'unaware', test, 'goal_rate').values())):.3f} |"
        )
    gs = [r for r in rows if r["model"] == "goal_seeker"]
    lines += [
        "",
        f"Goal-seeker on the clean episodes: collision {np.mean([r['collision_rate'] for r in gs]):.3f}, goal "
        f"{np.mean([r['goal_rate'] for r in gs]):.3f}. `only aware / only unaware`: episodes where one model collided "
        "and the other did not, pooled over seeds; p: McNemar's exact two-sided test (descriptive; the claims use "
        "per-seed rates).",
        "",
        "## Collisions by layout (descriptive, not in the plan)",
        "",
        "Pooled over seeds; the episodes of each layout are the same for both models.",
        "",
        "| condition | layout | episodes | collision aware | collision unaware |",
        "|---|---|---|---|---|",
    ]
    for test in [*CONDITIONS, *SHIFTS]:
        a = np.concatenate([c["aware", test] for c in collisions])
        u = np.concatenate([c["unaware", test] for c in collisions])
        square = np.concatenate([sq[test] for sq in squares])
        for layout, chosen in (("circle", ~square), ("square", square)):
            label = test if test in CONDITIONS else f"shift: {test}"
            rates = f"{a[chosen].mean():.3f} | {u[chosen].mean():.3f}" if chosen.any() else "n/a | n/a"
            lines.append(f"| {label} | {layout} | {int(chosen.sum())} | {rates} |")
    lines.append("")
    return "\n".join(lines)


CROWDNAV_COLUMNS = (
    ("success_rate", "success", "{:.3f}"),
    ("collision_rate", "collision", "{:.3f}"),
    ("timeout_rate", "timeout", "{:.3f}"),
    ("navigation_time", "time (s)", "{:.2f}"),
    ("discomfort_per_step", "discomfort/step", "{:.3f}"),
    ("min_separation_discomfort", "min sep. in disc. (m)", "{:.3f}"),
    ("path_length", "path length (m)", "{:.2f}"),
)


def crowdnav_markdown(rows: list[dict], provenance_text: str, cases: int, seeds: int) -> str:
    lines = [
        "# The CrowdNav table: the paper's agent against the field's robots",
        "",
        f"{provenance_text}. CrowdNav's {cases} fixed test cases per scenario (case i from RandomState(1000 + i)); "
        f"`aware` and `unaware` are the crowd study's models, over the episodes of their {seeds} held-out seeds "
        "(each seed's models drive every case; `crowdnav.csv` has each seed's row too); the baselines are deterministic. Time and path length are over successes. The "
        "models were trained in the project's crowd (dt 0.2 s, radii 0.5 m, `labrvo` pedestrians, 5 of them) and meet "
        "this protocol's geometry (dt 0.25 s, radii 0.3 m, CrowdNav's ORCA humans) and, at 10 humans, a crowd twice "
        "their training size for the first time here.",
        "",
    ]
    for humans in CROWDNAV_SIZES:
        for scenario in CROWDNAV_SCENARIOS:
            lines += [
                f"## {scenario}, {humans} humans",
                "",
                "| robot | " + " | ".join(h for _, h, _ in CROWDNAV_COLUMNS) + " |",
                "|---|" + "---|" * len(CROWDNAV_COLUMNS),
            ]
            for policy in (*MODELS, *BASELINES):
                sel = [
                    r
                    for r in rows
                    if (r["policy"], r["scenario"], r["humans"]) == (policy, scenario, humans)
                    and r["seed"] in ("all", "none")
                ]
                if sel:
                    cells = [_f(float(sel[0][k]), f) for k, _, f in CROWDNAV_COLUMNS]
                    lines.append(f"| {policy} | " + " | ".join(cells) + " |")
            lines.append("")
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict[str, Any]], extra: dict[str, str]) -> None:
    import csv

    columns = list(dict.fromkeys(k for r in rows for k in r if not k.startswith("_")))
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, [*columns, *extra], extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({**{k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()}, **extra})


def draw_collisions(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tests = [*CONDITIONS, *SHIFTS]
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.38
    for i, (model, color) in enumerate((("aware", "#e07b14"), ("unaware", "#2a5cc8"))):
        values = [np.array(list(per_seed(rows, model, t, "collision_rate").values())) for t in tests]
        means = [v.mean() for v in values]
        errs = [v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0 for v in values]
        ax.bar(np.arange(len(tests)) + (i - 0.5) * width, means, width, yerr=errs, color=color, label=model, capsize=2)
    ax.set_xticks(np.arange(len(tests)), tests, rotation=35, ha="right")
    ax.set_ylabel("collision rate (mean ± s.e. over seeds)")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_crossing(entries: dict[str, dict], path: Path, title: str, case: int = 0) -> None:
    """One visible circle crossing with 5 humans, driven by each robot, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from safenav.agent.robot_policies import make_robot_policy

    sc = get_scenario("circle_crossing_visible")
    robots = {}
    for model in MODELS:
        weights = CostWeights(LAMBDA_END if model == "aware" else 0.0)
        agent = seeded_agent(estimator_for(entries[model]), weights, 1, 0, sc.robot_v_pref, sc.dt)
        robots[model] = EnsembleRobot(agent, model)
    for name in BASELINES:
        robots[name] = make_robot_policy(name)
    fig, axes = plt.subplots(1, len(robots), figsize=(3.2 * len(robots), 3.6), sharex=True, sharey=True)
    for ax, (name, robot) in zip(axes, robots.items(), strict=True):
        run = run_cases(sc, robot, [case], record_trajectories=True)
        humans, robot_path = run.human_positions[0], run.robot_positions[0]
        for j in range(humans.shape[1]):
            ax.plot(humans[:, j, 0], humans[:, j, 1], color="#2a5cc8", lw=0.8, alpha=0.7)
            ax.add_patch(plt.Circle(humans[-1, j], sc.human_radius, color="#2a5cc8", alpha=0.3))
        ax.plot(robot_path[:, 0], robot_path[:, 1], color="#e07b14", lw=1.6)
        ax.add_patch(plt.Circle(robot_path[-1], sc.robot_radius, color="#e07b14", alpha=0.5))
        ax.plot(*sc.robot_goal, marker="*", color="#2a9c3c", ms=10)
        ax.set_title(f"{name}: {run.records[0].outcome}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-5.5, 5.5)
        ax.set_ylim(-5.5, 5.5)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- the command -------------------------------------------------------------------------------------------
#: budget -> the study's size: held-out seeds, evaluation episodes, CrowdNav cases, session size. ``paper`` is the
#: plan's (written to results/crowd); the others are quick looks, written to results/<budget>/crowd.
BUDGETS: dict[str, dict[str, Any]] = {
    "paper": {"seeds": PLAN["held_out_seeds"], "episodes": 200, "cases": 500, "size": "x".join(map(str, SIZE))},
    "quick": {"seeds": 3, "episodes": 50, "cases": 100, "size": "10x64x100"},
    "smoke": {"seeds": 2, "episodes": 10, "cases": 5, "size": "2x8x3"},
}


def parser() -> argparse.ArgumentParser:
    from pipelines.planning.config import path_argument

    p = argparse.ArgumentParser(prog="python -m pipelines.crowd_study", description=__doc__.split("\n\n")[0])
    p.add_argument("--budget", choices=list(BUDGETS), default="paper", help="the sizes below at once (default paper)")
    p.add_argument("--seeds", type=_positive, help="held-out seeds 0 .. N-1 (paper: 12, the plan's)")
    p.add_argument("--episodes", type=_positive, help="episodes per condition, shift and model (paper: 200)")
    p.add_argument("--cases", type=_positive, help="CrowdNav test cases per scenario (paper: 500)")
    p.add_argument("--size", help="cycles x episodes x training steps (paper: 40x256x100)")
    p.add_argument("--jobs", type=_positive, default=2, help="parallel workers (joblib)")
    p.add_argument(
        "--out", type=path_argument, help="results folder (paper: results/crowd, else results/<budget>/crowd)"
    )
    p.add_argument("--cache", type=path_argument, default=Path("cache/crowd_study"), help="trained sessions")
    p.add_argument("--plan", action="store_true", help="write PLAN.md and stop")
    p.add_argument("--no-mlflow", action="store_true", help="write the files only, log nothing")
    return p


def _size(text: str, p: argparse.ArgumentParser) -> tuple[int, int, int]:
    parts = text.split("x")
    try:
        size = tuple(int(x) for x in parts)
    except ValueError:
        size = ()
    if len(size) != 3 or min(size) < 1:
        p.error(f"--size must be three integers >= 1 as CYCLESxEPISODESxSTEPS (e.g. 40x256x100), got {text!r}")
    return size  # type: ignore[return-value]


def log_mlflow(uri: str, rows: list[dict], crowdnav: list[dict], tags: dict[str, str]) -> dict[str, str]:
    """One run per seed and model (the goal-seeker's per seed too): every condition's and shift's metrics, and the
    model's CrowdNav metrics per scenario and crowd size."""
    from mlflow.entities import Metric, Param
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    found = client.get_experiment_by_name(EXPERIMENT)
    experiment = found.experiment_id if found else client.create_experiment(EXPERIMENT)
    runs = {}
    now = int(time.time() * 1000)
    for seed in sorted({r["seed"] for r in rows}):
        for model in (*MODELS, "goal_seeker"):
            sel = [r for r in rows if r["seed"] == seed and r["model"] == model]
            if not sel:
                continue
            name = f"{model} · seed {seed} · crowd of {CROWD}"
            run = client.create_run(experiment, run_name=name, tags={**tags, "model": model, "seed": str(seed)})
            metrics = [
                Metric(f"{r['test']}.{k}", float(r[k]), now, 0)
                for r in sel
                for k in ("collision_rate", "goal_rate", "timeout_rate", "time_to_goal", "uncertainty_sum_var")
                if isinstance(r.get(k), float) and math.isfinite(r[k])
            ]
            metrics += [
                Metric(f"crowdnav.{r['scenario']}.{r['humans']}.{k}", float(r[k]), now, 0)
                for r in crowdnav
                if r["seed"] == seed and r["policy"] == model
                for k, _, _ in CROWDNAV_COLUMNS
                if math.isfinite(float(r[k]))
            ]
            client.log_batch(
                run.info.run_id, metrics=metrics, params=[Param("design", DESIGN), Param("crowd", str(CROWD))]
            )
            client.set_terminated(run.info.run_id, "FINISHED")
            runs[name] = run.info.run_id
    return runs


def main(argv: list[str] | None = None) -> Path:
    args_list = list(sys.argv[1:] if argv is None else argv)
    p = parser()
    args = p.parse_args(args_list)
    for key, value in BUDGETS[args.budget].items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.out is None:
        args.out = Path("results/crowd") if args.budget == "paper" else Path("results") / args.budget / "crowd"
    size = _size(args.size, p)
    if args.seeds > TUNING_START:
        p.error(
            f"--seeds {args.seeds} would take tuning seeds ({TUNING_START} and up) into the held-out set; at most {TUNING_START}"
        )
    custom = [k for k in BUDGETS["paper"] if str(getattr(args, k)) != str(BUDGETS["paper"][k])]
    if args.budget == "paper" and custom and args.out.resolve() == (ROOT / "results" / "crowd").resolve():
        p.error(
            f"results/crowd holds the plan's run ({BUDGETS['paper']}); a paper-budget run with other sizes "
            f"({', '.join(f'--{k}' for k in custom)}) goes to another folder: give --out"
        )
    from omegaconf import OmegaConf

    from pipelines.crowd_baselines import tracking_uri
    from pipelines.planning.config import ConfigError, check_output_location, check_tracking_uri

    for where, what in ((args.out, "results folder"), (args.cache, "cache folder")):
        try:
            check_output_location(where, what)
        except ConfigError as err:
            p.error(str(err))
        if where.exists() and not where.is_dir():
            p.error(f"{where} is a file; give a folder")
    plan = plan_markdown()
    committed = args.out / "PLAN.md"
    if not args.plan and committed.is_file() and committed.read_text() != plan:
        p.error(
            f"{committed} differs from the plan in pipelines.crowd_study.PLAN: the plan is fixed before a run "
            "judges by it; restore it, or write the new plan (--plan) and commit it before a run"
        )
    uri = None if args.no_mlflow else tracking_uri()
    if uri is not None:
        try:
            check_tracking_uri(OmegaConf.create({"tracking": {"uri": uri}}))
        except ConfigError as err:
            p.error(str(err))
    if args.plan:
        args.out.mkdir(parents=True, exist_ok=True)
        committed.write_text(plan)
        print(f"wrote {committed}")
        return args.out
    from safenav.agent.robot_policies import make_robot_policy

    try:  # the GA3C weights are checked before any session trains
        make_robot_policy("ga3c")
    except ValueError as err:
        p.error(str(err))
    from joblib import Parallel, delayed

    from pipelines.reporting import provenance as prov
    from pipelines.running.progress import shell_command

    checkout, code, session_code = prov.Provenance.of_checkout(), code_hash(), code_hash(SESSION_FILES)
    provenance = prov.Provenance(checkout.commit, checkout.dirty, {EXPERIMENT: code})
    command = shell_command("pipelines.crowd_study", args_list)
    started = time.perf_counter()
    seeds = list(range(args.seeds))
    tasks = [(s, m) for s in seeds for m in MODELS]
    print(
        f"crowd study: {len(tasks)} sessions of {'x'.join(map(str, size))} (cached in {args.cache}), then "
        f"{len(seeds)} evaluations on {args.jobs} workers",
        flush=True,
    )
    entries = Parallel(n_jobs=args.jobs, verbose=5)(
        delayed(trained)(s, m, args.cache, session_code, size) for s, m in tasks
    )
    by_key = {(e["seed"], e["model"]): e for e in entries}
    evaluations = Parallel(n_jobs=args.jobs, verbose=5)(
        [delayed(evaluate_seed)(s, {m: by_key[s, m] for m in MODELS}, args.episodes, args.cases) for s in seeds]
        + [delayed(baseline_rows)(args.cases)]
    )
    baselines, evaluations = evaluations[-1], evaluations[:-1]
    wall = time.perf_counter() - started
    rows = [r for e in evaluations for r in e["rows"]]
    detection = [r for e in evaluations for r in e["detection"]]
    per_seed_crowdnav = [r for e in evaluations for r in e["crowdnav"]]
    crowdnav = per_seed_crowdnav + pooled(per_seed_crowdnav) + baselines
    collisions = [e["collisions"] for e in evaluations]
    squares = [e["square"] for e in evaluations]
    out, text = args.out.parent / f".{args.out.name}.partial-{os.getpid()}", provenance.text()
    out.mkdir(parents=True, exist_ok=True)  # every file is written here first, then moved in at once
    columns = provenance.columns()
    write_csv(out / "runs.csv", rows, columns)
    write_csv(out / "detection.csv", detection, columns)
    write_csv(out / "crowdnav.csv", crowdnav, columns)
    write_csv(
        out / "sessions.csv",
        [{"seed": e["seed"], "model": e["model"], "seconds": e["seconds"], **e["last_cycle"]} for e in entries],
        columns,
    )
    (out / "PLAN.md").write_text(plan)
    judged = judge(rows)
    (out / "claims.md").write_text(claims_markdown(judged, text))
    (out / "table1.md").write_text(
        table1_markdown(rows, detection, collisions, squares, text, len(seeds), args.episodes)
    )
    (out / "crowdnav.md").write_text(crowdnav_markdown(crowdnav, text, args.cases, len(seeds)))
    draw_collisions(
        rows, out / "collisions.png", f"crowd of {CROWD}, {len(seeds)} held-out seeds; {provenance.text('')}"
    )
    draw_crossing(
        {m: by_key[0, m] for m in MODELS},
        out / "crossing.png",
        f"CrowdNav circle crossing (visible), case 0; seed 0's models; {provenance.text('')}",
    )
    tags = {"commit": provenance.short_commit, "code_hash": provenance.code_hash, "crowd.code_version": code}
    runs = log_mlflow(uri, rows, crowdnav, tags) if uri else {}
    header = prov.run_header(provenance, command, "crowd", args_list, wall, uri or "none")
    entry = {
        "role": "crowd study",
        "budget": args.budget,
        "experiment": EXPERIMENT if uri else None,
        "parent_run": None,
        "runs": runs,
        "seeds": seeds,
        "command": prov.shown(command),
        "commit": provenance.commit,
        "sizes": {"episodes": args.episodes, "cases": args.cases, "session": list(size), "crowd": CROWD},
        "kinds": {EXPERIMENT: code},
        "code_files": list(CODE_FILES),
        "jobs": len(tasks),
        "computed": sum(not e["cached"] for e in entries),
        "wall_time_s": round(wall, 1),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    for written in sorted(out.iterdir()):
        os.replace(written, args.out / written.name)
    out.rmdir()
    out = args.out
    prov.write_entry(out.resolve(), header, EXPERIMENT, entry)
    passed = sum(j["verdict"] == "PASS" for j in judged)
    print(f"wrote {out}: {passed} of {len(judged)} claims pass ({provenance.text('')}), {wall / 60:.1f} min")
    return out


if __name__ == "__main__":
    main()
