"""`python -m pipelines.resample key=value ...`: the resample stage on its own (see pipelines.stage)."""

import sys

from pipelines.stage import main

if __name__ == "__main__":
    sys.exit(main("resample"))
