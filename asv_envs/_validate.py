"""Validators shared by the config dataclasses and the env keyword arguments.

Each helper checks one public argument or field, named by `name` in its error
message (e.g. ``"Scenario.path_gains"`` or ``"dt"``), and returns the value
normalised to plain Python types (float, int, tuple of floats) or a read-only
float64 array, so that validated dataclasses stay hashable and JSON-able and
store exactly the floats they were given.

Rules (the same everywhere):

- TypeError for a wrong type: a str, None, a sequence or a bool where a number
  is meant; a float where an integer is meant (``n_vessels=2.7``, also ``3.0``);
  a scalar or a str where a vector is meant; a non-str where a name is meant.
- ValueError for a wrong value: NaN or +-inf (unless ``finite=False``), a sign
  or range violation, a wrong length or shape, a name not among the options.
- Numbers are Python int/float, numpy integer/floating scalars and 0-d numpy
  arrays of those; bool and numpy.bool_ are never numbers.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

_COUNT = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


def _is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def _scalar(v):
    """A 0-d numeric numpy array as its scalar; anything else unchanged."""
    if isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iuf":
        return v[()]
    return v


def _describe(positive, nonneg, finite, lo, hi, lo_open, hi_open) -> tuple:
    """(adjectives, range) of a message, e.g. ("positive finite", "") or ("finite", " in (0, 1)")."""
    words = []
    if positive:
        words.append("positive")
    elif nonneg:
        words.append("non-negative")
    if finite:
        words.append("finite")
    if lo is not None and hi is not None:
        rng = f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    elif lo is not None:
        rng = f" {'>' if lo_open else '>='} {lo:g}"
    elif hi is not None:
        rng = f" {'<' if hi_open else '<='} {hi:g}"
    else:
        rng = ""
    return " ".join(words), rng


def _check_real(v, positive, nonneg, finite, lo, hi, lo_open, hi_open):
    """(float, None) or (None, exception class) for a bad type / value."""
    v = _scalar(v)
    if _is_bool(v) or not isinstance(v, numbers.Real):
        return None, TypeError
    try:
        x = float(v)
    except (OverflowError, ValueError):  # an int too large for a float
        return None, ValueError
    if math.isnan(x) or (finite and math.isinf(x)):
        return None, ValueError
    if (positive and not x > 0) or (nonneg and not x >= 0):
        return None, ValueError
    if lo is not None and not (x > lo if lo_open else x >= lo):
        return None, ValueError
    if hi is not None and not (x < hi if hi_open else x <= hi):
        return None, ValueError
    return x, None


def real(name, v, *, positive=False, nonneg=False, finite=True, lo=None, hi=None, lo_open=False, hi_open=False,
         optional=False):
    """A real number as a Python float.

    Args:
        name: public name of the argument or field, used in the error message.
        v: the value (int, float, numpy scalar or 0-d array; not bool).
        positive: require v > 0. nonneg: require v >= 0.
        finite: reject +-inf (NaN is always rejected).
        lo, hi: bounds, inclusive unless lo_open / hi_open.
        optional: None is accepted and returned as None.
    Returns:
        float(v), the same value.
    Raises:
        TypeError if v is not a number; ValueError if it breaks a constraint.
    """
    if optional and v is None:
        return None
    x, err = _check_real(v, positive, nonneg, finite, lo, hi, lo_open, hi_open)
    if err is not None:
        adj, rng = _describe(positive, nonneg, finite, lo, hi, lo_open, hi_open)
        raise err(f"{name} must be a {adj + ' ' if adj else ''}number{rng}{' or None' if optional else ''}, got {v!r}")
    return x


def integer(name, v, lo=None, hi=None, *, optional=False) -> int | None:
    """An integer as a Python int (int or numpy integer; not bool, not float).

    Raises:
        TypeError if v is not an integer (2.7 and 3.0 included); ValueError if outside [lo, hi].
    """
    if optional and v is None:
        return None
    v0 = v
    v = _scalar(v)
    rng = ("" if lo is None else f" >= {lo}") if hi is None else (f" in {lo}..{hi}" if lo is not None else f" <= {hi}")
    msg = f"{name} must be an integer{rng}{' or None' if optional else ''}, got {v0!r}"
    if _is_bool(v) or not isinstance(v, numbers.Integral):
        raise TypeError(msg)
    i = int(v)
    if (lo is not None and i < lo) or (hi is not None and i > hi):
        raise ValueError(msg)
    return i


def sequence(name, v, what="a sequence"):
    """v as a list of its items if it is a sequence (not a str) or an array of rank >= 1, else TypeError.

    `what` describes the expected value in the message, e.g. "two positive finite numbers".
    """
    if isinstance(v, np.ndarray):
        if v.ndim == 0:
            raise TypeError(f"{name} must be {what}, got {v!r}")
        return list(v)
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise TypeError(f"{name} must be {what}, got {v!r}")
    return list(v)


def vector(name, v, n, *, positive=False, nonneg=False, finite=True, lo=None, hi=None, lo_open=False, hi_open=False,
           optional=False) -> tuple | None:
    """A length-n vector (tuple, list or 1-d array) as a tuple of Python floats.

    Each element obeys the same constraints as `real`. None is accepted (and
    returned) when `optional`.

    Raises:
        TypeError if v is not a sequence or holds a non-number; ValueError for a
        wrong length or an element breaking a constraint.
    """
    if optional and v is None:
        return None
    adj, rng = _describe(positive, nonneg, finite, lo, hi, lo_open, hi_open)
    what = f"{_COUNT.get(n, n)} {adj + ' ' if adj else ''}numbers{rng}{' or None' if optional else ''}"
    if isinstance(v, np.ndarray) and v.ndim > 1:
        raise ValueError(f"{name} must be {what}, got an array of shape {v.shape}")
    items = sequence(name, v, what)
    if len(items) != n:
        raise ValueError(f"{name} must be {what}, got {v!r} (length {len(items)})")
    out = []
    for item in items:
        x, err = _check_real(item, positive, nonneg, finite, lo, hi, lo_open, hi_open)
        if err is not None:
            raise err(f"{name} must be {what}, got {v!r}")
        out.append(x)
    return tuple(out)


def integers(name, v, *, lo=None, hi=None) -> tuple:
    """A sequence of integers (any length) as a tuple of Python ints; rules of `integer`."""
    items = sequence(name, v, "a sequence of integers")
    return tuple(integer(f"{name}[{k}]", x, lo, hi) for k, x in enumerate(items))


def choice(name, v, options, *, what=None):
    """One of `options` (e.g. a kind name). Returns v (a str as a plain str).

    Raises:
        TypeError if the options are names and v is not a str; ValueError if v is not among them.
    """
    opts = list(options)
    known = sorted(opts) if all(isinstance(o, str) for o in opts) else opts
    if all(isinstance(o, str) for o in opts) and not isinstance(v, str):
        raise TypeError(f"{name} must be a name, one of {known}, got {v!r}")
    try:
        ok = v in opts
    except TypeError:  # unhashable or uncomparable
        ok = False
    if not ok:
        head = f"unknown {what} {v!r}; " if what else ""
        raise ValueError(f"{head}{name} must be one of {known}, got {v!r}")
    return str(v) if isinstance(v, str) else v


def flag(name, v) -> bool:
    """A bool (Python or numpy); 0/1 and other values are a TypeError."""
    if not _is_bool(v):
        raise TypeError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def string(name, v) -> str:
    """A str (numpy str included) as a plain str."""
    if not isinstance(v, str):
        raise TypeError(f"{name} must be a str, got {v!r}")
    return str(v)


def array(name, v, shape, *, finite=True, min_rows=0) -> np.ndarray:
    """A numeric array as a new read-only float64 array of the given shape.

    Args:
        shape: tuple of ints or None (any size), e.g. (None, 3).
        min_rows: least size of the first axis.
    Raises:
        TypeError for non-numeric data (bool, str, object); ValueError for a wrong
        shape, a ragged nesting or a non-finite entry.
    """
    want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    try:
        a = np.asarray(v)
    except ValueError:  # ragged nesting
        raise ValueError(f"{name} must be a numeric array of shape {want}, got a ragged sequence") from None
    if a.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a numeric array of shape {want}, got dtype {a.dtype} from {v!r}")
    a = np.array(a, dtype=np.float64)  # a copy: the read-only flag never reaches the caller's array
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if a.ndim and a.shape[0] < min_rows:
        raise ValueError(f"{name} needs at least {min_rows} row(s), got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()!r}")
    a.setflags(write=False)
    return a


def instance(name, v, cls):
    """v itself if it is a `cls`, else TypeError."""
    if not isinstance(v, cls):
        raise TypeError(f"{name} must be a {cls.__name__}, got {type(v).__name__} {v!r}")
    return v
