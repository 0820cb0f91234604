"""Camera layouts: the eight NAC stations (Fig. 6.1-6.2) and the two laboratory configurations
of the thesis' evaluation (§9, Fig. 9.1-9.2).

NAC stations (§6.1): 2.5-3.0 m from the isocentre, all converging on it; stations 2, 3, 7 and 8 at
beam level, stations 1, 4, 5 and 6 above the horizontal.  Azimuths are measured from +Z towards +X::

    station    1     2     3      4      5      6      7      8
    azimuth    45°   45°   −45°   −45°   135°   −135°  135°   −135°
    elevation  40°   0°    0°     40°    40°    40°    0°     0°
    distance   3.0   2.8   2.8    3.0    3.0    3.0    2.8    2.8  m

Every station looks along a diagonal of the control frame's square plan, so that it sees two of
the frame's four target faces (a station facing one face squarely would see only ten nearly
coplanar targets, which a DLT cannot resolve).  That puts each elevated station above a
beam-level one; at 40° elevation and 45° from both faces the targets are seen at about 57°
incidence, while at 45° elevation the nearer ones would reach 65-70°, too oblique to centre well.
No station sits on the beam line: the beam delivery equipment fills it up to about 1.5 m from
the chair on +Z, and the beam stops in the wall on −Z.

The treatment triple is stations 1, 2 and 3: 90° of horizontal convergence between cameras 2 and
3 (as planned for the NAC, §9) and camera 1 above camera 2.  The seated patient faces +Z at the
chair's axis origin (:mod:`spg.room.head`), between cameras 2 and 3.

Laboratory configurations (Fig. 9.1-9.2; positions read from the text, the figures give no
coordinates):

* configuration 1, photogrammetry laboratory: three cameras at about the level of the control
  frame; cameras 2 and 3 converge at about 75°, camera 1 between them faces the frame's front
  squarely and so sees one face only (the thesis: 8 targets, too few to model lens distortion),
  the cameras look roughly along Z, which is therefore the weakest coordinate (Fig. 9.4);
* configuration 2, mechanical-engineering laboratory: camera 1 only 2 m from the frame with an
  8 mm fixed lens, facing it; cameras 2 and 3 with 80° of horizontal convergence.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

from spg.errors import InputError
from spg.room.elements import THESIS_CAMERA, CameraModel, Station, StationLevel

__all__ = ["NAC_TREATMENT_STATIONS", "LayoutName", "RoomLayout", "layout", "nac_stations"]

#: (number, azimuth°, elevation°, distance mm) of the eight NAC stations.
_NAC: tuple[tuple[int, float, float, float], ...] = (
    (1, 45.0, 40.0, 3000.0),
    (2, 45.0, 0.0, 2800.0),
    (3, -45.0, 0.0, 2800.0),
    (4, -45.0, 40.0, 3000.0),
    (5, 135.0, 40.0, 3000.0),
    (6, -135.0, 40.0, 3000.0),
    (7, 135.0, 0.0, 2800.0),
    (8, -135.0, 0.0, 2800.0),
)
NAC_TREATMENT_STATIONS: tuple[int, int, int] = (1, 2, 3)


class LayoutName(enum.Enum):
    """The layouts :func:`layout` knows."""

    NAC = "nac"
    LAB_1 = "lab1"
    LAB_2 = "lab2"


@dataclass(frozen=True)
class RoomLayout:
    """Camera stations, which of them carry cameras, and the camera on each.

    Parameters
    ----------
    name : LayoutName
    stations : tuple of Station
        Every mount in the room (numbers unique).
    active : tuple of int
        Station numbers that carry a camera, in camera order (camera 1 is ``active[0]``).
    cameras : Mapping[int, CameraModel]
        The camera model on each active station.
    camera_names : tuple of str, optional
        Names of the cameras on ``active``, in order; default ``cam1``, ``cam2``, … (the names
        of ``room.toml``).
    """

    name: LayoutName
    stations: tuple[Station, ...]
    active: tuple[int, ...]
    cameras: Mapping[int, CameraModel] = field(default_factory=dict)
    camera_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        numbers = [s.number for s in self.stations]
        if len(set(numbers)) != len(numbers):
            raise InputError("station numbers must be unique", field="stations")
        missing = [n for n in self.active if n not in numbers]
        if missing:
            raise InputError(f"no station {missing[0]} in layout {self.name.value}", field="active")
        if len(set(self.active)) != len(self.active) or not self.active:
            raise InputError("active stations must be distinct and not empty", field="active")
        no_camera = [n for n in self.active if n not in self.cameras]
        if no_camera:
            raise InputError(f"active station {no_camera[0]} has no camera", field="cameras")
        object.__setattr__(self, "cameras", dict(self.cameras))
        names = tuple(self.camera_names) or tuple(f"cam{k}" for k in range(1, len(self.active) + 1))
        if len(names) != len(self.active) or len(set(names)) != len(names) or not all(names):
            raise InputError(
                "camera names must be distinct, non-empty and one per active station",
                field="camera_names",
            )
        object.__setattr__(self, "camera_names", names)

    def station(self, number: int) -> Station:
        """The station with ``number``."""
        for s in self.stations:
            if s.number == number:
                return s
        raise InputError(f"no station {number} in layout {self.name.value}", field="station")

    def with_cameras(
        self,
        active: tuple[int, ...],
        model: CameraModel | None = None,
        camera_names: tuple[str, ...] = (),
    ) -> RoomLayout:
        """The same stations with cameras on ``active`` (all ``model``, default the current)."""
        cameras = {
            n: model if model is not None else self.cameras.get(n, THESIS_CAMERA) for n in active
        }
        return RoomLayout(self.name, self.stations, active, cameras, camera_names)


def nac_stations() -> tuple[Station, ...]:
    """The eight camera stations of the NAC treatment room (Fig. 6.1-6.2)."""
    return tuple(
        Station.polar(
            number,
            distance,
            azimuth,
            elevation,
            StationLevel.ELEVATED if elevation > 20 else StationLevel.BEAM_LEVEL,
        )
        for number, azimuth, elevation, distance in _NAC
    )


def layout(name: LayoutName = LayoutName.NAC, model: CameraModel = THESIS_CAMERA) -> RoomLayout:
    """A preset layout.

    Parameters
    ----------
    name : LayoutName
        ``NAC`` (eight stations, cameras on 1, 2, 3), ``LAB_1`` or ``LAB_2`` (§9).
    model : CameraModel
        Camera body for the zoom-lens cameras (the thesis camera by default).
    """
    if name is LayoutName.NAC:
        return RoomLayout(
            name,
            nac_stations(),
            NAC_TREATMENT_STATIONS,
            dict.fromkeys(NAC_TREATMENT_STATIONS, model),
        )
    if name is LayoutName.LAB_1:
        # Fig. 9.1: all at about the frame's level, 75° between cameras 2 and 3, ~3 m away.
        stations = (
            Station.polar(1, 3000.0, 0.0, 8.0, StationLevel.BEAM_LEVEL),
            Station.polar(2, 3000.0, 37.5, 5.0, StationLevel.BEAM_LEVEL),
            Station.polar(3, 3000.0, -37.5, 5.0, StationLevel.BEAM_LEVEL),
        )
        return RoomLayout(name, stations, (1, 2, 3), dict.fromkeys((1, 2, 3), model))
    if name is LayoutName.LAB_2:
        # Fig. 9.2: camera 1 only 2 m away with an 8 mm lens; 80° between cameras 2 and 3.
        stations = (
            Station.polar(1, 2000.0, 0.0, 15.0, StationLevel.BEAM_LEVEL),
            Station.polar(2, 2800.0, 40.0, 5.0, StationLevel.BEAM_LEVEL),
            Station.polar(3, 2800.0, -40.0, 5.0, StationLevel.BEAM_LEVEL),
        )
        cameras = {1: model.with_fixed_lens(8.0), 2: model, 3: model}
        return RoomLayout(name, stations, (1, 2, 3), cameras)
    raise InputError(f"unknown layout {name!r}", field="layout")  # pragma: no cover
