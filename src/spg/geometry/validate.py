"""One small helper that checks array shapes at public boundaries (kornia style)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from spg.errors import ShapeError

FloatArray = NDArray[np.float64]


def as_array(
    value: Any,
    shape: tuple[int | None, ...],
    name: str,
    *,
    finite: bool = True,
) -> FloatArray:
    """Return ``value`` as a float64 array of the given shape or raise :class:`ShapeError`.

    Parameters
    ----------
    value : array_like
        The argument to check.
    shape : tuple of int or None
        Expected shape; ``None`` matches any length along that axis.
    name : str
        The argument's name, used in the error message.
    finite : bool, optional
        Also require every element to be finite (default).

    Returns
    -------
    ndarray of float64
        The validated array (a copy only when a conversion was needed).
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be numeric: {exc}") from None
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        want_text = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name} must have shape {want_text}, got {array.shape}")
    if finite and not np.all(np.isfinite(array)):
        raise ShapeError(f"{name} contains non-finite values")
    return array
