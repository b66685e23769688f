"""Two evaluators of the simulator's arithmetic: numpy arrays for batches, Python floats for one episode.

The simulator's kernels (ORCA, the pedestrian policies, the step) are written once
with arithmetic operators, comparisons, ``&``/``|`` and the few functions below.
Run on ``(n_envs,)`` arrays with :data:`ARRAY_OPS` they step a batch; run on
Python floats with :data:`SCALAR_OPS` they step one episode about ten times
faster than numpy can on length-1 arrays. Both evaluators use only IEEE-754
operations that are correctly rounded (``+ - * /`` and ``sqrt``), so the two give
bit-identical results for the same inputs: the single environment and the vector
environment produce the same trajectories.

Kernels must evaluate both sides of a ``where`` without raising: the scalar
``sqrt`` of a negative number and the scalar ``inv`` of zero return NaN and
infinity, as numpy does, instead of raising.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

__all__ = ["ARRAY_OPS", "SCALAR_OPS", "Ops"]


class Ops:
    """The operations a kernel may call besides arithmetic operators."""

    where: Any
    sqrt: Any
    minimum: Any
    maximum: Any
    inv: Any  # 1 / x
    errstate: Any  # context that silences floating-point warnings


class _ArrayOps(Ops):
    where = staticmethod(np.where)
    sqrt = staticmethod(np.sqrt)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)

    @staticmethod
    def inv(x):
        return 1 / x

    @staticmethod
    def errstate():
        return np.errstate(all="ignore")


def _where(cond, a, b):
    return a if cond else b


def _sqrt(x):
    return math.sqrt(x) if x >= 0 else math.nan


def _minimum(a, b):
    # np.minimum: NaN if either is NaN, else the smaller.
    if a != a or b != b:
        return math.nan
    return b if b < a else a


def _maximum(a, b):
    if a != a or b != b:
        return math.nan
    return b if b > a else a


def _inv(x):
    if x == 0:
        return math.copysign(math.inf, x)
    return 1 / x


class _ScalarOps(Ops):
    where = staticmethod(_where)
    sqrt = staticmethod(_sqrt)
    minimum = staticmethod(_minimum)
    maximum = staticmethod(_maximum)
    inv = staticmethod(_inv)
    errstate = staticmethod(contextlib.nullcontext)


ARRAY_OPS: Ops = _ArrayOps()
SCALAR_OPS: Ops = _ScalarOps()
