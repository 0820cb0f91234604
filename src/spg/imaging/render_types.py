"""What a rendering is made of: targets, sensor, optics, lighting and the result with its truth.

The data types of :mod:`spg.imaging.synth` (which re-exports them); see there for the model.
Object space in mm, pixels ``(column, row)`` with the centre of the top-left pixel at
``(0, 0)``, grey levels ("DN") and electrons as stated per field.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.errors import InputError
from spg.geometry.validate import FloatArray, as_array
from spg.imaging.refine import NoiseModel

__all__ = [
    "Discs",
    "Lighting",
    "Optics",
    "RenderQuality",
    "RenderSettings",
    "RenderTruth",
    "Rendering",
    "Sensor",
]


class RenderQuality(enum.Enum):
    """Pixel integration method (see the module notes)."""

    EXACT = "exact"
    FAST = "fast"


#: Largest lens blur σ a scene may ask for, pixels.
MAX_PSF_SIGMA_PX = 20.0


def _positive(value: float, name: str, *, zero: bool = False) -> float:
    ok = math.isfinite(value) and (value >= 0 if zero else value > 0)
    if not ok:
        raise InputError(f"must be {'≥ 0' if zero else 'positive'}, got {value}", field=name)
    return float(value)


@dataclass(frozen=True)
class Sensor:
    """The camera's sensor and digitiser.

    Parameters
    ----------
    e_per_dn : float
        Electrons per grey level.
    read_noise_e : float
        Read noise, electrons (1 σ).
    full_well_e : float
        Charge a pixel holds before blooming, electrons.
    black_level_dn : float
        Grey level of zero signal.
    blooming : bool
        Spill charge beyond the full well along the column.
    """

    e_per_dn: float = 40.0
    read_noise_e: float = 20.0
    full_well_e: float = 10_000.0
    black_level_dn: float = 8.0
    blooming: bool = True

    def __post_init__(self) -> None:
        _positive(self.e_per_dn, "e_per_dn")
        _positive(self.read_noise_e, "read_noise_e", zero=True)
        _positive(self.full_well_e, "full_well_e")
        _positive(self.black_level_dn, "black_level_dn", zero=True)

    def noise_model(self) -> NoiseModel:
        """The matching :class:`~spg.imaging.refine.NoiseModel` (grey levels)."""
        return NoiseModel(self.e_per_dn, self.read_noise_e / self.e_per_dn, self.black_level_dn)


@dataclass(frozen=True)
class Optics:
    """Lens blur (Gaussian PSF σ, pixels) and illumination fall-off exponent (cos^k)."""

    psf_sigma_px: float = 0.6
    falloff_exponent: float = 4.0

    def __post_init__(self) -> None:
        _positive(self.psf_sigma_px, "psf_sigma_px", zero=True)
        _positive(self.falloff_exponent, "falloff_exponent", zero=True)
        # The blur kernel spans 8σ; beyond this a "target" is a smear and the work unbounded
        # (σ = 1000 px once took 1.96 GB).
        if self.psf_sigma_px > MAX_PSF_SIGMA_PX:
            raise InputError(
                f"must be at most {MAX_PSF_SIGMA_PX:g} pixels, got {self.psf_sigma_px:g}",
                field="psf_sigma_px",
            )


@dataclass(frozen=True)
class Lighting:
    """Target and background brightness.

    Parameters
    ----------
    target_level_dn : float
        Grey levels above black of a pixel wholly covered by a target that faces the camera at
        ``reference_distance_mm`` on the optical axis, before blur.
    reference_distance_mm : float
    retro_exponent : float
        Retro-reflectance falls as ``cos(entrance angle)^retro_exponent``.
    ambient_dn : float
        Uniform dark-background level, grey levels above black.
    """

    target_level_dn: float = 200.0
    reference_distance_mm: float = 3000.0
    retro_exponent: float = 1.0
    ambient_dn: float = 6.0

    def __post_init__(self) -> None:
        _positive(self.target_level_dn, "target_level_dn", zero=True)
        _positive(self.reference_distance_mm, "reference_distance_mm")
        _positive(self.retro_exponent, "retro_exponent", zero=True)
        _positive(self.ambient_dn, "ambient_dn", zero=True)


@dataclass(frozen=True)
class RenderSettings:
    """Everything about a rendering but the scene.

    Parameters
    ----------
    sensor, optics, lighting
    quality : RenderQuality
    supersample : int
        Sub-samples per pixel side (1-32).
    noise : bool
        Photon and read noise; off gives the expected image, quantised.
    """

    sensor: Sensor = field(default_factory=Sensor)
    optics: Optics = field(default_factory=Optics)
    lighting: Lighting = field(default_factory=Lighting)
    quality: RenderQuality = RenderQuality.EXACT
    supersample: int = 8
    noise: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.supersample, int) or not 1 <= self.supersample <= 32:
            raise InputError(
                f"must be an integer 1-32, got {self.supersample}", field="supersample"
            )


@dataclass(frozen=True)
class Discs:
    """K circular retro-reflective targets.

    Parameters
    ----------
    ids : tuple of str
    centres : (K, 3) float64
        Disc centres, object mm.
    normals : (K, 3) float64
        Outward normals (normalised on construction).
    diameters : (K,) float64
        mm.
    reflectance : (K,) float64, optional
        Relative retro-reflectance (default 1).
    """

    ids: tuple[str, ...]
    centres: FloatArray
    normals: FloatArray
    diameters: FloatArray
    reflectance: FloatArray | None = None

    def __post_init__(self) -> None:
        k = len(self.ids)
        if len(set(self.ids)) != k:
            raise InputError("target ids must be unique", field="ids")
        c = as_array(self.centres, (k, 3), "centres")
        n = as_array(self.normals, (k, 3), "normals")
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm < 1e-12):
            raise InputError("a target normal is zero", field="normals")
        d = as_array(self.diameters, (k,), "diameters")
        if np.any(d <= 0):
            raise InputError("target diameters must be positive", field="diameters")
        refl = np.ones(k) if self.reflectance is None else as_array(self.reflectance, (k,), "r")
        if np.any(refl < 0):
            raise InputError("reflectance must be ≥ 0", field="reflectance")
        object.__setattr__(self, "ids", tuple(str(i) for i in self.ids))
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "normals", n / norm[:, None])
        object.__setattr__(self, "diameters", d)
        object.__setattr__(self, "reflectance", refl)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def facing(
        cls, ids: Sequence[str], centres: ArrayLike, diameter: float, towards: ArrayLike
    ) -> Discs:
        """Discs of one diameter, each facing the point ``towards`` (e.g. a camera centre)."""
        c = as_array(centres, (len(ids), 3), "centres")
        t = as_array(towards, (3,), "towards")
        return cls(tuple(ids), c, t - c, np.full(len(ids), float(diameter)))

    def moved(self, centres: ArrayLike, normals: ArrayLike | None = None) -> Discs:
        """The same targets at new positions (and orientations), e.g. a moving patient."""
        return Discs(
            self.ids,
            np.asarray(centres, dtype=np.float64),
            self.normals if normals is None else np.asarray(normals, dtype=np.float64),
            self.diameters,
            self.reflectance,
        )


@dataclass(frozen=True)
class RenderTruth:
    """What was rendered, for checking detections.

    Attributes
    ----------
    ids : tuple of str
    projected_px : (K, 2)
        ``Camera.project_pixel`` of each disc centre.
    ellipse_px : (K, 2)
        Centre of each disc's image (the perspective ellipse), pixels — what an unbiased
        centring should find; differs from ``projected_px`` by the tiny perspective bias.
    visible : (K,) bool
        In front of the camera, facing it and (at least partly) inside the image.
    boxes : (K, 4) int64
        The pixel block rendered for each target ``(left, top, width, height)`` (zeros where
        not visible), including the blur margin; may reach past the image edge.
    level_e : (K,) float64
        Electrons of a wholly covered pixel of each target after every fall-off, before blur.
    """

    ids: tuple[str, ...]
    projected_px: FloatArray
    ellipse_px: FloatArray
    visible: NDArray[np.bool_]
    boxes: NDArray[np.int64]
    level_e: FloatArray


@dataclass(frozen=True)
class Rendering:
    """A rendered frame and its truth.

    Attributes
    ----------
    image : (H, W) uint8
    truth : RenderTruth
    expected_dn : (H, W) float32 or None
        The noise-free image in grey levels before quantisation (when asked for).
    """

    image: NDArray[np.uint8]
    truth: RenderTruth
    expected_dn: NDArray[np.float32] | None = None
