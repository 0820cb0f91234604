"""The room model a configuration describes: its layout, extra stations and cameras.

Kept beside the configuration (which already builds on :mod:`spg.room`) so that both the
composition root (:mod:`spg.assembly`) and the simulated room (:mod:`spg.sim.room`) can build
the same :class:`~spg.room.model.Room` from a :class:`~spg.config.model.RoomConfig` without
either importing the other.
"""

from __future__ import annotations

from dataclasses import replace

from spg.config.model import CameraPreset, RoomConfig
from spg.errors import InputError
from spg.room.elements import MACHINE_VISION_CAMERA, THESIS_CAMERA, Station
from spg.room.model import Room, standard_room
from spg.room.presets import LayoutName, RoomLayout, layout

__all__ = ["room_for_config"]


def room_for_config(config: RoomConfig) -> Room:
    """The room model a configuration describes: its layout, extra stations and cameras.

    Raises
    ------
    InputError
        For a camera on an unknown station or two cameras on one station.
    """
    base = layout(config.layout)
    stations = {s.number: s for s in base.stations}
    for extra in config.stations:
        stations[extra.number] = Station.polar(
            extra.number, extra.distance_mm, extra.azimuth_deg, extra.elevation_deg
        )
    active = tuple(c.station for c in config.cameras)
    for c in config.cameras:
        if c.station not in stations:
            raise InputError(f"no station {c.station}", source=config.source, field=c.name)
    if len(set(active)) != len(active):
        raise InputError("two cameras on one station", source=config.source, field="cameras")
    models = {
        CameraPreset.THESIS: THESIS_CAMERA,
        CameraPreset.MACHINE_VISION: MACHINE_VISION_CAMERA,
    }
    cameras = {}
    for c in config.cameras:
        model = models[c.model]
        if config.layout is not LayoutName.NAC and c.station in base.cameras:
            # The laboratory layouts keep their lenses (configuration 2's 8 mm on camera 1).
            lab = base.cameras[c.station]
            model = replace(model, focal_length_mm=lab.focal_length_mm, zoom_range_mm=None)
        cameras[c.station] = model
    room_layout = RoomLayout(
        config.layout,
        tuple(stations[n] for n in sorted(stations)),
        active,
        cameras,
        tuple(c.name for c in config.cameras),
    )
    return standard_room(room_layout=room_layout)
