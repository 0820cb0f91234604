"""The parts of the treatment room: beam frame, camera stations, cameras, target sets, lights and
distractors (§6.1-6.3, §7.2-7.4).  :mod:`spg.room.model` assembles them into a room.

The beam coordinate system (§6.2)
---------------------------------
* origin at the isocentre (the "beam tumour point": the beam line meets the chair's vertical axis);
* +Y vertical, up;
* +Z along the beam towards the beam delivery system (the beam enters the patient from +Z);
* +X completes a right-handed system.

The floor is 1250 mm below the beam line (§7.2).  A station's direction is given by its azimuth,
measured in the horizontal XZ plane from +Z towards +X, and its elevation above the horizontal::

    centre = d · (cos e · sin a,  sin e,  cos e · cos a)

Every camera of the room looks at the isocentre with its image +y towards +Y (Fig. 6.1-6.2: "the
camera axes will all converge at the tumour point").
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from spg.errors import InputError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.frames import RigidTransform
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "FLOOR_Y_MM",
    "ISOCENTRE",
    "MACHINE_VISION_CAMERA",
    "THESIS_CAMERA",
    "CameraModel",
    "Distractor",
    "DistractorKind",
    "RingLight",
    "Station",
    "StationLevel",
    "TargetSet",
    "station_camera",
]

ISOCENTRE: FloatArray = np.zeros(3)
ISOCENTRE.setflags(write=False)
#: Height of the raised floor in the beam frame, mm (§7.2: about 1.25 m below the beam line).
FLOOR_Y_MM = -1250.0


class StationLevel(enum.Enum):
    """Where a station sits (§6.1): at beam level or about 45° above the horizontal."""

    BEAM_LEVEL = "beam_level"
    ELEVATED = "elevated"


@dataclass(frozen=True)
class Station:
    """A camera mount in the treatment room (Fig. 6.1-6.2).

    Parameters
    ----------
    number : int
        Station number (1-8 at the NAC).
    centre : (3,) array_like
        Where the perspective centre sits, beam mm.
    level : StationLevel
    aim : (3,) array_like, optional
        The point the camera axis passes through, beam mm (default the isocentre).
    """

    number: int
    centre: FloatArray
    level: StationLevel
    aim: FloatArray = field(default_factory=lambda: ISOCENTRE.copy())

    def __post_init__(self) -> None:
        if int(self.number) != self.number or self.number < 1:
            raise InputError(f"must be a positive integer, got {self.number}", field="number")
        for name in ("centre", "aim"):
            v = as_array(getattr(self, name), (3,), name).copy()
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if np.linalg.norm(self.centre - self.aim) < 100.0:
            raise InputError("a station must be at least 100 mm from its aim point", field="centre")

    @classmethod
    def polar(
        cls,
        number: int,
        distance_mm: float,
        azimuth_deg: float,
        elevation_deg: float,
        level: StationLevel | None = None,
    ) -> Station:
        """A station at ``distance_mm`` from the isocentre in the direction (azimuth, elevation).

        The level defaults to ``ELEVATED`` above 20° elevation, else ``BEAM_LEVEL``.
        """
        a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
        centre = distance_mm * np.array([np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)])
        if level is None:
            level = StationLevel.ELEVATED if elevation_deg > 20.0 else StationLevel.BEAM_LEVEL
        return cls(number=number, centre=centre, level=level)

    @property
    def distance_mm(self) -> float:
        """Distance from the aim point, mm."""
        return float(np.linalg.norm(self.centre - self.aim))

    @property
    def azimuth_deg(self) -> float:
        """Azimuth of the centre about the aim, from +Z towards +X, degrees in (−180, 180]."""
        d = self.centre - self.aim
        return float(np.degrees(np.arctan2(d[0], d[2])))

    @property
    def elevation_deg(self) -> float:
        """Elevation of the centre above the aim's horizontal, degrees."""
        d = self.centre - self.aim
        return float(np.degrees(np.arctan2(d[1], np.hypot(d[0], d[2]))))

    def exterior(self) -> Exterior:
        """Nominal exterior orientation: at ``centre`` looking at ``aim``, image +y up."""
        return Exterior.look_at(self.centre, self.aim, up=(0.0, 1.0, 0.0))


@dataclass(frozen=True)
class CameraModel:
    """A camera body with its lens and digitiser.

    Parameters
    ----------
    name : str
    chip_width_mm, chip_height_mm : float
        Sensitive area of the chip, mm.
    width_px, height_px : int
        Digitised image size (columns, rows).
    focal_length_mm : float
        Principal distance set on the lens, mm (positive here; the collinearity camera uses
        ``c = −focal_length_mm``, see :mod:`spg.geometry.camera`).
    frame_rate_hz : float
        Frames per second.
    zoom_range_mm : tuple of float, optional
        ``(min, max)`` of a zoom lens; the focal length must lie inside.  ``None`` for a fixed
        lens.
    """

    name: str
    chip_width_mm: float
    chip_height_mm: float
    width_px: int
    height_px: int
    focal_length_mm: float
    frame_rate_hz: float
    zoom_range_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("chip_width_mm", "chip_height_mm", "focal_length_mm", "frame_rate_hz"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"must be positive, got {value}", field=name)
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise InputError(f"must be a positive number of pixels, got {value}", field=name)
        if self.zoom_range_mm is not None:
            lo, hi = self.zoom_range_mm
            if not 0 < lo <= hi:
                raise InputError(f"bad zoom range {self.zoom_range_mm}", field="zoom_range_mm")
            if not lo <= self.focal_length_mm <= hi:
                raise InputError(
                    f"{self.focal_length_mm} mm is outside the zoom range {lo}-{hi} mm",
                    field="focal_length_mm",
                )

    @property
    def pixel_mm(self) -> tuple[float, float]:
        """``(sh, sv)``: horizontal and vertical image-pixel size, mm (§2.4)."""
        return self.chip_width_mm / self.width_px, self.chip_height_mm / self.height_px

    @property
    def frame_interval_s(self) -> float:
        """Seconds between frames."""
        return 1.0 / self.frame_rate_hz

    def pixel_geometry(self) -> PixelGeometry:
        """The raster: chip size / pixel count, origin at the image centre (Eq. 2.52-2.53)."""
        return PixelGeometry.from_chip(
            self.chip_width_mm, self.chip_height_mm, self.width_px, self.height_px
        )

    def interior(self) -> Interior:
        """Ideal interior orientation: ``c = −focal_length_mm``, principal point at the centre."""
        return Interior(c=-self.focal_length_mm)

    def with_focal_length(self, focal_length_mm: float) -> CameraModel:
        """The same body with the zoom set to ``focal_length_mm`` (validated against the range)."""
        return replace(self, focal_length_mm=focal_length_mm)

    def with_fixed_lens(self, focal_length_mm: float) -> CameraModel:
        """The same body with its zoom exchanged for a fixed lens (as in configuration 2, §9)."""
        return replace(self, focal_length_mm=focal_length_mm, zoom_range_mm=None)

    def target_image_size_px(self, diameter_mm: float, distance_mm: float) -> tuple[float, float]:
        """Image size (columns, rows) of a target facing the camera (Fig. 8.5, §8.5).

        ``size_on_chip = diameter · f / distance``; divided by the pixel sizes.
        """
        on_chip = diameter_mm * self.focal_length_mm / distance_mm
        sh, sv = self.pixel_mm
        return on_chip / sh, on_chip / sv


#: The thesis camera (§3, §8.5, §9.4): a 6.0 × 4.5 mm CCD chip digitised to 512 × 512 pixels,
#: a 12.5-75 mm zoom and CCIR video at 25 frames per second.  The zoom is set to its shortest,
#: 12.5 mm (the §8.5 example uses 13 mm): from 2.8-3 m the 60 cm control frame seen along its
#: diagonal, and from above, must fit the 4.5 mm chip height for calibration; the head then
#: spans about 60 pixels (an eighth of the width) and an 8 mm target spans about 3 × 4 pixels.
THESIS_CAMERA = CameraModel(
    name="ccir-512",
    chip_width_mm=6.0,
    chip_height_mm=4.5,
    width_px=512,
    height_px=512,
    focal_length_mm=12.5,
    frame_rate_hz=25.0,
    zoom_range_mm=(12.5, 75.0),
)

#: A modern machine-vision default: 3.2 MP global-shutter sensor, 3.45 µm square pixels
#: (2048 × 1536, 7.07 × 5.30 mm), 12 mm lens and 100 frames per second (such cameras run at
#: 60-120 Hz).  An 8 mm target at 2.8 m spans about 10 pixels.
MACHINE_VISION_CAMERA = CameraModel(
    name="mv-2048",
    chip_width_mm=2048 * 0.00345,
    chip_height_mm=1536 * 0.00345,
    width_px=2048,
    height_px=1536,
    focal_length_mm=12.0,
    frame_rate_hz=100.0,
)


def station_camera(station: Station, model: CameraModel) -> Camera:
    """The nominal collinearity camera of ``model`` on ``station`` (ideal lens)."""
    return Camera(
        interior=model.interior(), exterior=station.exterior(), pixel=model.pixel_geometry()
    )


@dataclass(frozen=True)
class TargetSet:
    """Circular retro-reflective targets: named points with their surface normals and sizes.

    Parameters
    ----------
    frame : str
        The frame the coordinates are in (``"beam"``, ``"frame"``, ``"patient"``, …).
    ids : tuple of str
    points : (N, 3) array_like
        Target centres, mm.
    normals : (N, 3) array_like
        Outward normals (normalised here).
    diameters_mm : (N,) array_like or float
        Target diameters, mm.
    """

    frame: str
    ids: tuple[str, ...]
    points: FloatArray
    normals: FloatArray
    diameters_mm: FloatArray

    def __post_init__(self) -> None:
        ids = tuple(str(i) for i in self.ids)
        if len(set(ids)) != len(ids):
            raise InputError("target ids must be unique", field="ids")
        n = len(ids)
        p = as_array(self.points, (n, 3), "points").copy()
        nv = as_array(self.normals, (n, 3), "normals").copy()
        lengths = np.linalg.norm(nv, axis=1)
        if np.any(lengths < 1e-12):
            raise InputError("a target normal is zero", field="normals")
        nv /= lengths[:, None]
        d = np.broadcast_to(np.asarray(self.diameters_mm, dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise InputError("target diameters must be positive", field="diameters_mm")
        for a in (p, nv, d):
            a.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "normals", nv)
        object.__setattr__(self, "diameters_mm", d)

    def __len__(self) -> int:
        return len(self.ids)

    def transformed(self, transform: RigidTransform) -> TargetSet:
        """The same targets in ``transform.target`` (``transform.source`` must be this frame)."""
        if transform.source != self.frame:
            raise InputError(f"{transform.name} cannot map targets given in frame '{self.frame}'")
        return TargetSet(
            frame=transform.target,
            ids=self.ids,
            points=transform.apply(self.points),
            normals=transform.apply_vectors(self.normals),
            diameters_mm=self.diameters_mm,
        )

    def subset(self, ids: Iterable[str]) -> TargetSet:
        """The targets ``ids`` in that order (each must exist)."""
        index = {i: k for k, i in enumerate(self.ids)}
        wanted = [str(i) for i in ids]
        missing = [i for i in wanted if i not in index]
        if missing:
            raise InputError(f"no target with id {', '.join(missing)}", field="ids")
        rows = [index[i] for i in wanted]
        return TargetSet(
            self.frame,
            tuple(wanted),
            self.points[rows],
            self.normals[rows],
            self.diameters_mm[rows],
        )

    def as_dict(self) -> dict[str, FloatArray]:
        """``{id: (3,) point}``."""
        return {i: self.points[k] for k, i in enumerate(self.ids)}

    @staticmethod
    def concatenate(frame: str, sets: Iterable[TargetSet]) -> TargetSet:
        """Join target sets that are all in ``frame`` (ids must stay unique)."""
        parts = list(sets)
        for s in parts:
            if s.frame != frame:
                raise InputError(f"target set in frame '{s.frame}', expected '{frame}'")
        if not parts:
            return TargetSet(frame, (), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
        return TargetSet(
            frame,
            tuple(i for s in parts for i in s.ids),
            np.vstack([s.points for s in parts]),
            np.vstack([s.normals for s in parts]),
            np.concatenate([s.diameters_mm for s in parts]),
        )


@dataclass(frozen=True)
class RingLight:
    """A ring strobe centred on a camera's lens (§6.3), which makes retro-targets bright.

    Parameters
    ----------
    on : bool
    target_intensity : float
        Grey value (0-255) a fully lit, face-on retro-target reaches with the light on.
    background_intensity : float
        Mean grey value of the diffusely lit surround (the room is dimmed, §8.1.1).
    """

    on: bool = True
    target_intensity: float = 235.0
    background_intensity: float = 18.0

    def __post_init__(self) -> None:
        for name in ("target_intensity", "background_intensity"):
            value = getattr(self, name)
            if not 0.0 <= value <= 255.0:
                raise InputError(f"must be a grey value in [0, 255], got {value}", field=name)

    def lit_target_intensity(self) -> float:
        """Peak grey value of a face-on retro-target under this light.

        Without the ring light a retro-target reflects like diffuse white, a few times the
        background (§6.3: "several hundred to over one thousand times" dimmer than when lit).
        """
        if self.on:
            return self.target_intensity
        return min(255.0, 2.5 * self.background_intensity)


class DistractorKind(enum.Enum):
    """Things other than targets that can look bright (§6.3, §9.3)."""

    #: Specular reflection off the varnished wood of the seat and backrest (§9.3).
    GLOSSY_WOOD = "glossy_wood"
    #: Sunlight or a room lamp on a wall or the floor: a broad bright patch (§6.3, §8.1.1).
    SUNLIGHT = "sunlight"


@dataclass(frozen=True)
class Distractor:
    """A bright non-target in the room, beam frame.

    Parameters
    ----------
    kind : DistractorKind
    centre : (3,) array_like
        Where it is, beam mm (for glossy wood, in the chair-zero pose: it moves with the chair).
    size_mm : float
        Diameter of a highlight, or the side of a sunlit patch, mm.
    intensity : float
        Peak grey value it adds.
    normal : (3,) array_like
        Surface normal; a highlight is seen only by cameras within 60° of it.
    """

    kind: DistractorKind
    centre: FloatArray
    size_mm: float
    intensity: float
    normal: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        for name in ("centre", "normal"):
            v = as_array(getattr(self, name), (3,), name).copy()
            if name == "normal":
                if np.linalg.norm(v) < 1e-12:
                    raise InputError("must not be zero", field="normal")
                v /= np.linalg.norm(v)
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if not np.isfinite(self.size_mm) or self.size_mm <= 0:
            raise InputError(f"must be positive, got {self.size_mm}", field="size_mm")
        if not 0.0 < self.intensity <= 255.0:
            raise InputError(f"must be in (0, 255], got {self.intensity}", field="intensity")
