"""`make reproduce`: turn a fresh clone into the paper's Table 1 and figures.

The pipeline lands stage by stage. This entry point runs what exists and says
plainly what does not exist yet; it never writes a number that no run produced.
"""

from __future__ import annotations

import sys

from pipelines import demo_episode

PLAN = """\
safenav reproduce — what runs today and what is still to land

  [done]    environment: safenav/PedestrianAvoidance-v0 with RVO (ORCA), non-cooperative
            and static pedestrians, the four test conditions, single and vector forms.
            Drawn now to docs/episode.png.
  [done]    agent: ensemble, MPC and the observe-act-train loop (safenav/), first version.
  [done]    pipeline: Hydra stages collect, resample, train, evaluate, aggregate; the sweep
            (python -m pipelines.sweep +scenario=all seed=range(20)); MLflow tracking
            (make ui) and a content-addressed cache. `make sweep-smoke` runs it in under a minute.
  [pending] results: results/table1.{csv,md,tex}, collisions.png, local_minima.png,
            novelty_1d.png, regional_uncertainty.png, trajectories.png, claims.md.

No table or figure of the paper is produced until those stages exist.
"""


def main() -> int:
    demo_episode.main(["--out", "docs/episode.png"])
    print()
    print(PLAN)
    return 0


if __name__ == "__main__":
    sys.exit(main())
