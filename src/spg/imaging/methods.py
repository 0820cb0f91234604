"""The choices a detection is made with (thesis §4.2.3, §4.3.1), in a module that loads nothing.

The command line offers these as option values (``spg detect --polarity … --method …``), so its
help must not import OpenCV or SciPy to list them; :mod:`spg.imaging.threshold`,
:mod:`spg.imaging.search` and :mod:`spg.imaging.refine` export them too.
"""

from __future__ import annotations

import enum

__all__ = ["Polarity", "RefineMethod", "SearchMethod", "ThresholdMethod"]


class Polarity(enum.Enum):
    """Whether targets are brighter (retro-reflective) or darker than their surround."""

    BRIGHT = "bright"
    DARK = "dark"


class ThresholdMethod(enum.Enum):
    """How :func:`spg.imaging.threshold.suggest_threshold` picks t."""

    OTSU = "otsu"
    PLATEAU = "plateau"


class SearchMethod(enum.Enum):
    """Which search routine finds the targets' extents."""

    CHAINCODE = "chaincode"
    COMPONENTS = "components"
    CONTOURS = "contours"


class RefineMethod(enum.Enum):
    """Which centre a detection reports."""

    NONE = "none"
    GAUSSIAN = "gaussian"
