"""Does a training session learn? Untrained vs trained agent on the training distribution.

    python -m pipelines.learning_check --cycles 20 --episodes 128 --lambda-start -500 --out results/learning_check.json

Trains one session (against ``--pedestrian``, RVO by default), then evaluates the untrained and the trained ensemble (lambda_v
at the schedule's end) on ``--eval-episodes`` clean episodes, the trained one on
noisy observations, and the trained one with lambda_v = 0. A stop-gap until the Hydra pipeline tracks such runs in MLflow.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import torch

from safenav.agent import EnsembleAgent
from safenav.ensemble import EnsembleConfig, LSTMEnsemble, save_ensemble
from safenav.novelty import NOVEL_CONDITIONS
from safenav.sim import EnvConfig
from safenav.training import TrainConfig, rollout, train_session


def evaluate(ensemble, config: TrainConfig, env: EnvConfig, episodes: int, seed: int, condition: str,
             lambda_var: float | None = None) -> dict:  # fmt: skip
    lambda_var = config.lambda_var_end if lambda_var is None else lambda_var
    agent = EnsembleAgent(ensemble, config.weights(lambda_var), episodes,
                          generator=torch.Generator().manual_seed(seed))  # fmt: skip
    return rollout(agent, env, episodes, seed=10**6 + seed, corruption=NOVEL_CONDITIONS[condition]).metrics()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cycles", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=128, help="episodes per training cycle")
    parser.add_argument("--train-steps", type=int, default=200)
    parser.add_argument("--lambda-start", type=float, default=-50000.0)
    parser.add_argument("--lambda-end", type=float, default=200.0)
    parser.add_argument("--class-balance", action="store_true", help="weight positives by neg/pos")
    parser.add_argument("--label", default="horizon", choices=["horizon", "episode"])
    parser.add_argument("--save", type=Path, default=None, help="write the trained ensemble here")
    parser.add_argument("--pedestrian", default="rvo", help="pedestrian policy of training and evaluation")
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("results/learning_check.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    start = time.perf_counter()
    env = EnvConfig(pedestrian=args.pedestrian)
    config = TrainConfig(num_cycles=args.cycles, episodes_per_cycle=args.episodes, train_steps_per_cycle=args.train_steps,
                         lambda_var_start=args.lambda_start, lambda_var_end=args.lambda_end, label=args.label,
                         class_balance=args.class_balance)  # fmt: skip
    untrained = LSTMEnsemble(EnsembleConfig(), generator=torch.Generator().manual_seed(args.seed))
    report = {"args": {k: str(v) for k, v in vars(args).items()}, "train_config": asdict(config)}
    report["untrained_clean"] = evaluate(untrained, config, env, args.eval_episodes, args.seed, "train")

    def log(cycle, metrics):
        print(f"cycle {cycle:3d} " + " ".join(f"{k}={v:.4g}" for k, v in metrics.items()), flush=True)

    session = train_session(args.seed, env, EnsembleConfig(), config, on_cycle=log)
    report["cycles"] = session.cycles
    if args.save is not None:
        save_ensemble(session.ensemble, args.save)
    for condition in ("train", "noise"):
        report[f"trained_{condition}"] = evaluate(
            session.ensemble, config, env, args.eval_episodes, args.seed, condition
        )
    # The same trained ensemble without the variance penalty (the unaware cost).
    report["trained_train_lambda_var_0"] = evaluate(
        session.ensemble, config, env, args.eval_episodes, args.seed, "train", lambda_var=0.0
    )
    report["wall_time_s"] = time.perf_counter() - start
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    for key in ("untrained_clean", "trained_train", "trained_noise", "trained_train_lambda_var_0"):
        print(key, json.dumps(report[key]))
    return report


if __name__ == "__main__":
    main()
