"""Argument checks shared by the imaging modules: one place that says what an image is."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError, ShapeError

GreyImage = NDArray[np.uint8]

__all__ = ["GreyImage", "as_grey", "check_level", "check_threshold"]


def as_grey(image: Any, name: str = "image") -> GreyImage:
    """Return ``image`` as a C-contiguous ``(H, W)`` uint8 array or raise.

    Parameters
    ----------
    image : array_like
        An 8-bit grey image, rows × columns.
    name : str
        The argument's name for the error message.

    Raises
    ------
    InputError
        When the image is not 8-bit (wrong bit depth) or is empty.
    ShapeError
        When it is not two-dimensional.
    """
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise InputError(
            f"must be an 8-bit grey image (uint8), got dtype {array.dtype}", field=name
        )
    if array.ndim != 2:
        raise ShapeError(f"{name} must be a 2-D grey image (rows, columns), got {array.shape}")
    if array.size == 0:
        raise InputError(f"is empty (shape {array.shape})", field=name)
    return np.ascontiguousarray(array)


def check_threshold(value: Any, name: str = "threshold") -> int:
    """An integer grey level ``0 … 255`` (the thesis' ILUT threshold t, §4.2.3)."""
    return check_level(value, name)


def check_level(value: Any, name: str) -> int:
    """An integer grey level in ``0 … 255`` or :class:`InputError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, float | np.floating) and float(value).is_integer():
            value = int(value)
        else:
            raise InputError(f"must be an integer grey level 0-255, got {value!r}", field=name)
    if not 0 <= int(value) <= 255:
        raise InputError(f"must be a grey level in 0-255, got {value}", field=name)
    return int(value)
