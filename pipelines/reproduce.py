"""`make reproduce`: every study of ``conf/studies/``, then the paper's Table 1, figures and claims from them.

    python -m pipelines.reproduce [--budget paper|quick|smoke] [--seeds 20] [--n-jobs -1] [--out results]
    python -m pipelines.reproduce --status [--budget ...] [--out ...]
    python -m pipelines.reproduce --studies gentle,episode_label [--budget ...]

A study is one file of ``conf/studies/`` (:mod:`pipelines.planning.studies`): its sweep
overrides, seeds and budget per size, its MLflow experiment, and what it publishes into
which folder. The run (:mod:`pipelines.running.reproduction`) plans and checks every
study's sweep before any runs, runs them through :mod:`pipelines.sweep` (cached and
tracked), writes each study's outputs from its FINISHED MLflow runs, a ``provenance.json``
into each results folder (:mod:`pipelines.reporting.provenance`) and the run record into
the results folder's ``README.md`` (between ``<!-- reproduce:begin -->`` and
``<!-- reproduce:end -->``), and logs them on the studies' parent runs.

Only ``--budget paper`` (with each study's own seed count) writes ``results/``, the
committed results; another budget writes ``results/<budget>/`` (git-ignored) and its own
MLflow experiments (``<experiment>_<budget>``), and ``--seeds`` (the seeds of the studies
with ``cli_seeds: true``) at the paper budget writes ``results/paper-<N>-seeds/``. Every
table, claims file and figure names its budget, seed counts, commit and job code hash.

``--studies`` runs only the studies named and those their outputs read (a Table 1's side studies and
the Table 1 a side study's files are written with, the study a ``compare`` sets beside, every
diagnosis study), into ``results/<budget>-studies/`` (``results/paper-<N>-seeds-studies/`` with
``--seeds``; git-ignored; never into the folder of a run of every study, whose run record names them
all). It costs those studies' jobs only (e.g. `gentle` from an empty cache: 13 min at the paper
budget); ``make reproduce`` then remakes ``results/`` with those jobs from the cache.

At ``--budget paper`` this is about 2 h 20 min of work on two cores from an empty cache (the
committed results: 2 h 19 min over three invocations, the virtual environment and some test runs
included); every finished job is
cached, so an interrupted run (Ctrl-C) continues where it stopped: it ends with one line
naming the command that resumes it. It prints its plan first. Bad arguments exit 2.

``--status`` computes nothing: it lists each results folder of the budget as current, or
stale with the kinds whose job code changed since its ``provenance.json`` (or unknown,
i.e. stale, without one), in seconds.
"""

from __future__ import annotations

import sys

from pipelines.planning.studies import BUDGETS, STUDY_NAMES, Study, default_out, load_study
from pipelines.running import reproduction

__all__ = ["BUDGETS", "STUDY_NAMES", "Study", "default_out", "load_study", "main"]


def main(argv: list[str] | None = None) -> int:
    """``--status``, or the run (exit codes: 0, 2 for bad arguments, 130 when interrupted, 1 when a study failed)."""
    raw = list(argv if argv is not None else sys.argv[1:])
    args = reproduction.parser(__doc__.splitlines()[0]).parse_args(raw)
    return reproduction.status(args) if args.status else reproduction.main(args, raw)


if __name__ == "__main__":
    sys.exit(main())
