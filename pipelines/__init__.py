"""The pipeline: entry points (``python -m pipelines.<name>``) that turn configuration into library calls.

Its third-party dependencies live in the project's virtual environment; run from
another interpreter, every entry point stops here with one line saying so, rather
than with a ModuleNotFoundError traceback from deep inside an import.
"""

import importlib.util as _util

_NEEDED = ("omegaconf", "hydra", "mlflow", "torch", "joblib", "numpy", "pandas", "yaml")
_missing = [name for name in _NEEDED if _util.find_spec(name) is None]
if _missing:
    raise SystemExit(
        f"error: this Python ({__import__('sys').executable}) lacks {', '.join(_missing)}: "
        "run `make venv` first, then use .venv/bin/python (or `source .venv/bin/activate`)"
    )
