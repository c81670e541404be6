"""Input validation shared by every module: one exception type, one-line messages.

The CLI catches :class:`ForceoptError` and prints its message without a traceback, so each message
names the offending input and says what is wrong with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ForceoptError(ValueError):
    """Bad input or an unusable result; the message is a single line meant for the user."""


def check_shape(name: str, array, expected: Sequence[int | None]) -> None:
    """Raise if ``array.shape`` does not match ``expected`` (``None`` matches any size).

    ``expected`` may start with ``...`` (Ellipsis) to allow any leading batch dims.
    """
    shape = tuple(array.shape)
    exp = tuple(expected)
    if exp and exp[0] is Ellipsis:
        tail = exp[1:]
        ok = len(shape) >= len(tail) and all(
            e is None or s == e for s, e in zip(shape[len(shape) - len(tail):], tail)
        )
    else:
        ok = len(shape) == len(exp) and all(e is None or s == e for s, e in zip(shape, exp))
    if not ok:
        pretty = "(" + ", ".join("..." if e is Ellipsis else ("N" if e is None else str(e)) for e in exp) + ")"
        raise ForceoptError(f"{name}: expected shape {pretty}, got {shape}")


def check_finite(name: str, array) -> None:
    """Raise if ``array`` holds NaN or inf, naming the first bad index."""
    arr = np.asarray(array.detach().cpu() if hasattr(array, "detach") else array)
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ForceoptError(f"{name}: non-finite value {arr[idx]} at index {idx}")


def check_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ForceoptError(f"{name}: must be a positive finite number, got {value}")


def check_choice(name: str, value, choices: Sequence[str]) -> None:
    """One line naming the input and the valid choices when ``value`` is not one of ``choices``."""
    if value not in choices:
        raise ForceoptError(f"{name}: expected one of {', '.join(choices)}, got {value!r}")
