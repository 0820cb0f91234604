"""The geometry's enumerated choices, in a module that loads no NumPy.

The command line names them in its options (``spg calibrate --distortion``, ``spg survey
--vertical``), and a command's ``--help`` must not load the mathematics to show them; the
modules that use them (:mod:`spg.geometry.dlt`, :mod:`spg.geometry.survey`) import them from
here, and they are named from there as before.
"""

from __future__ import annotations

import enum

from spg.errors import InputError

__all__ = ["DistortionModel", "VerticalAngle"]


class DistortionModel(enum.Enum):
    """Which additional parameters (Eq. 2.45) a DLT calibration estimates."""

    NONE = "none"
    K1 = "k1"
    K1K2 = "k1k2"
    K1K2K3 = "k1k2k3"
    BROWN = "brown"
    FULL = "full"

    @property
    def names(self) -> tuple[str, ...]:
        """The estimated coefficients.

        ``brown`` is radial k1, k2 with decentring p1, p2; ``full`` adds k3.
        """
        return _MODEL_NAMES[self]

    @classmethod
    def from_names(cls, names: tuple[str, ...] | list[str]) -> DistortionModel:
        """The model that estimates exactly ``names`` (in any order)."""
        wanted = set(names)
        for model, model_names in _MODEL_NAMES.items():
            if set(model_names) == wanted:
                return model
        raise InputError(
            f"no distortion model estimates exactly {sorted(wanted)}; models: "
            + ", ".join(f"{m.value} {list(n)}" for m, n in _MODEL_NAMES.items()),
            field="parameters",
        )


_MODEL_NAMES: dict[DistortionModel, tuple[str, ...]] = {
    DistortionModel.NONE: (),
    DistortionModel.K1: ("k1",),
    DistortionModel.K1K2: ("k1", "k2"),
    DistortionModel.K1K2K3: ("k1", "k2", "k3"),
    DistortionModel.BROWN: ("k1", "k2", "p1", "p2"),
    DistortionModel.FULL: ("k1", "k2", "k3", "p1", "p2"),
}


class VerticalAngle(enum.Enum):
    """How the vertical angle is counted."""

    ZENITH = "zenith"
    """From the zenith, 0° up to 180° down (90° horizontal)."""
    ELEVATION = "elevation"
    """Above the horizon, −90° to 90°."""
