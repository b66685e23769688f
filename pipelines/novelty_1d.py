"""The paper's 1-D regional-novelty figure: ``python -m pipelines.novelty_1d [--seed 0]``.

Trains the bootstrapped MC-dropout MLP ensemble of ``safenav.regional_1d`` on
obstacles on the agent's right only, then writes ``results/novelty_1d.png``
(predictions and uncertainty against the agent's heading for a known obstacle at
+30 degrees and a novel one at -30 degrees) and ``results/novelty_1d.json``
(accuracy and mean variance over bearings on each side). A stop-gap until the
study runs through the tracked pipeline.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from safenav.regional_1d import Geometry, collision_label, make_dataset, train_mlp_ensemble  # noqa: E402

SAMPLES = 20  # dropout samples per member


def evaluate_side(model, side: str, seed: int, geometry: Geometry) -> dict[str, float]:
    x, y = make_dataset(4000, np.random.default_rng(10_000 + seed), side, geometry)
    mean, var = model.mean_and_variance(x, SAMPLES, torch.Generator().manual_seed(seed))
    return {"accuracy": float(((mean > 0.5) == (y > 0.5)).mean()), "mean_variance": float(var.mean()),
            "mean_variance_colliding": float(var[y > 0.5].mean()),
            "mean_variance_free": float(var[y < 0.5].mean())}  # fmt: skip


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=4000, help="training pairs (heading, bearing)")
    parser.add_argument("--steps", type=int, default=1500, help="Adam steps")
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    geometry = Geometry()
    x, y = make_dataset(args.samples, np.random.default_rng(args.seed), "right", geometry)
    model = train_mlp_ensemble(x, y, seed=args.seed, steps=args.steps)
    report = {"args": {k: str(v) for k, v in vars(args).items()},
              "right (training side)": evaluate_side(model, "right", args.seed, geometry),
              "left (novel side)": evaluate_side(model, "left", args.seed, geometry)}  # fmt: skip
    alpha = np.linspace(-geometry.max_angle, geometry.max_angle, 361).astype(np.float32)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for row, (beta_deg, title) in enumerate(
        ((30, "known obstacle (right, +30°)"), (-30, "novel obstacle (left, -30°)"))
    ):
        beta = np.full_like(alpha, np.radians(beta_deg))
        mean, var = model.mean_and_variance(np.stack([alpha, beta], 1), SAMPLES, torch.Generator().manual_seed(1))
        label = collision_label(alpha, beta, geometry)
        deg = np.degrees(alpha)
        ax = axes[row, 0]
        ax.fill_between(deg, 0, label, step="mid", color="tab:blue", alpha=0.15, label="true collision")
        ax.plot(deg, mean, color="tab:red", label="E[P(collision)]")
        std = np.sqrt(var)
        ax.fill_between(deg, np.clip(mean - 2 * std, 0, 1), np.clip(mean + 2 * std, 0, 1), color="tab:red", alpha=0.2,
                        label="± 2 std (N = 100)")  # fmt: skip
        ax.set_ylabel("P(collision)")
        ax.set_title(title)
        ax.legend(fontsize=8, loc="upper left")
        ax = axes[row, 1]
        ax.plot(deg, var, color="tab:green")
        ax.axvline(beta_deg, color="tab:blue", ls="--", lw=1, label="obstacle bearing")
        ax.set_ylabel("Var(P(collision))")
        ax.set_title(f"uncertainty, {title}")
        ax.legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("agent heading (degrees, + = right)")
    ymax = max(ax.get_ylim()[1] for ax in axes[:, 1])
    for ax in axes[:, 1]:
        ax.set_ylim(0, ymax)
    fig.suptitle(
        "Regional novelty in 1-D: MLP ensemble (5 members x 20 MC-dropout masks) trained on right-side obstacles only"
    )
    fig.tight_layout()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out_dir / "novelty_1d.png", dpi=100)
    plt.close(fig)
    (args.out_dir / "novelty_1d.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
