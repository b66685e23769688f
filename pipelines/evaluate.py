"""`python -m pipelines.evaluate key=value ...`: the evaluate stage on its own (see pipelines.stage)."""

import sys

from pipelines.stage import main

if __name__ == "__main__":
    sys.exit(main("evaluate"))
