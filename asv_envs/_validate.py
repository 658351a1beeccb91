"""Validators for configuration values: one clear error naming the argument, numpy scalars accepted.

(Provisional: the lead's copy; merged with the validation branch.)
"""

from __future__ import annotations

import math
import numbers

import numpy as np


def _is_real(v) -> bool:
    return isinstance(v, (numbers.Real, np.floating, np.integer)) and not isinstance(v, (bool, np.bool_))


def real(name, v, *, positive=False, nonneg=False, finite=True, lo=None, hi=None) -> float:
    """v as a float; TypeError if not a real number (bool rejected), ValueError if out of range."""
    if not _is_real(v):
        raise TypeError(f"{name} must be a real number, got {v!r}")
    x = float(v)
    if math.isnan(x) or (finite and not math.isfinite(x)):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    if positive and not x > 0:
        raise ValueError(f"{name} must be positive, got {v!r}")
    if nonneg and not x >= 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    if lo is not None and x < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v!r}")
    if hi is not None and x > hi:
        raise ValueError(f"{name} must be <= {hi}, got {v!r}")
    return x


def integer(name, v, lo=None, hi=None) -> int:
    """v as an int; TypeError unless an integer (numpy ints accepted; bool and floats rejected)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer, got {v!r}")
    x = int(v)
    if lo is not None and x < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v!r}")
    if hi is not None and x > hi:
        raise ValueError(f"{name} must be <= {hi}, got {v!r}")
    return x


def vector(name, v, n, *, broadcast=False, **kw) -> tuple:
    """v as a tuple of n floats (each validated as `real`); a scalar is repeated n times if broadcast."""
    if broadcast and _is_real(v):
        v = (v,) * n
    if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
        raise TypeError(f"{name} must be a sequence of {n} numbers, got {v!r}")
    if isinstance(v, np.ndarray) and v.ndim != 1:
        raise ValueError(f"{name} must be a sequence of {n} numbers, got an array of shape {v.shape}")
    if len(v) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(v)}: {v!r}")
    return tuple(real(f"{name}[{k}]", x, **kw) for k, x in enumerate(v))
