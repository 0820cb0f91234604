"""The files a configured room names (``room.toml`` ``[survey]``, camera ``sensor`` and ``lens``).

Part of the composition root: it reads them with :mod:`spg.formats` into what the workflow
uses — the :class:`~spg.workflow.context.Survey`, each real camera's raster and the lens
cameras that predict a first calibration (§8.1.2).  A file's defect is an
:class:`~spg.errors.InputError` naming the configuration, the key and the file; a value the
configuration leaves out is never replaced by the room model's nominal one: the stage that
needs it is refused, naming the key (docs/CONFIG.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spg.config import CameraConfig, CameraKind, RoomConfig, SensorConfig
from spg.errors import InputError
from spg.formats.lens import read_lens
from spg.formats.surveyed import SurveyedPoints, read_surveyed_points
from spg.geometry.camera import Camera, ProjectiveCamera
from spg.geometry.dlt import DLTCamera
from spg.geometry.frames import RigidTransform
from spg.geometry.pixel import PixelGeometry
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.room.elements import TargetSet
from spg.room.model import Room
from spg.workflow.context import Survey

__all__ = ["configured_survey", "lens_cameras", "sensor_pixel"]


def _key_error(config: RoomConfig, key: str, exc: InputError) -> InputError:
    return InputError(f"{exc}", source=config.source, field=key)


def _read(config: RoomConfig, key: str, path: Path) -> SurveyedPoints:
    try:
        return read_surveyed_points(path)
    except InputError as exc:
        raise _key_error(config, key, exc) from None


def _targets(
    config: RoomConfig, key: str, surveyed: SurveyedPoints, model: TargetSet, what: str
) -> TargetSet:
    """The surveyed positions with the design's normals and sizes, target by target."""
    known = set(model.ids)
    unknown = [i for i in surveyed.ids if i not in known]
    if unknown:
        raise InputError(
            f"{surveyed.source}: {', '.join(unknown)} {'is' if len(unknown) == 1 else 'are'} "
            f"not {what} (ids: {', '.join(model.ids)})",
            source=config.source,
            field=key,
        )
    design = model.subset(surveyed.ids)
    return TargetSet("beam", surveyed.ids, surveyed.xyz_mm, design.normals, design.diameters_mm)


def configured_survey(config: RoomConfig, room: Room) -> Survey:
    """The ``[survey]`` files as a :class:`Survey` (an absent file: that stage is refused).

    The files give the positions (beam frame, mm); each target's normal and diameter come from
    the control frame's and the chair's design (a target's id says which face it is on).

    Raises
    ------
    InputError
        A file that cannot be read or parsed, or a target id the design does not have.
    """
    missing: dict[str, str] = {}
    control = chair = None
    where = config.source
    if config.survey.control is not None:
        points = _read(config, "survey.control", config.survey.control)
        control = _targets(
            config, "survey.control", points, room.control_frame.targets_beam(), "control targets"
        )
    else:
        missing["control"] = (
            f"{where}: survey.control is not configured: this stage needs the control frame's "
            "surveyed targets (a file as spg survey writes it, docs/CONFIG.md)"
        )
    if config.survey.chair is not None:
        points = _read(config, "survey.chair", config.survey.chair)
        zero = RigidTransform(
            source="patient", target="beam", matrix=beam_from_patient(ChairAxes(), ChairGeometry())
        )
        design = room.chair_targets.transformed(zero)
        chair = _targets(config, "survey.chair", points, design, "chair targets")
    else:
        missing["chair_zero"] = (
            f"{where}: survey.chair is not configured: this stage needs the chair targets "
            "surveyed at chair zero (docs/CONFIG.md)"
        )
    return Survey(control, chair, missing=missing)


def _index(config: RoomConfig, camera: CameraConfig) -> int:
    return config.cameras.index(camera)


def sensor_pixel(config: RoomConfig, camera: CameraConfig) -> PixelGeometry:
    """A real camera's raster from its ``sensor`` table (Eq. 2.52-2.53).

    Raises
    ------
    InputError
        No sensor configured (every stage that grabs needs it), or an impossible raster.
    """
    key = f"cameras[{_index(config, camera)}].sensor"
    sensor: SensorConfig | None = camera.sensor
    if sensor is None:
        raise InputError(
            f"is not configured for {camera.name!r} ({camera.kind.value}): the stages need its "
            "pixel_mm, resolution_px and principal_point_px",
            source=config.source,
            field=key,
        )
    (sh, sv), (width, height), (cx, cy) = (
        sensor.pixel_mm,
        sensor.resolution_px,
        sensor.principal_point_px,
    )
    try:
        return PixelGeometry(sh=sh, sv=sv, cx=cx, cy=cy, width=width, height=height)
    except InputError as exc:
        raise InputError(exc.detail, source=config.source, field=f"{key}.{exc.field}") from None


def lens_cameras(
    config: RoomConfig, room: Room, pixels: dict[str, PixelGeometry]
) -> dict[int, ProjectiveCamera]:
    """Each real camera's lens file as its station's prediction camera, by station number.

    A calibration file is the whole camera; a bundle result's interior orientation is placed on
    the camera's station (its nominal exterior orientation).  Cameras without ``lens`` are left
    out: their first calibration is refused, naming the key.

    Raises
    ------
    InputError
        A lens file that cannot be read, naming the key.
    """
    out: dict[int, ProjectiveCamera] = {}
    for camera in config.cameras:
        if camera.kind is CameraKind.SIM or camera.lens is None:
            continue
        key = f"cameras[{_index(config, camera)}].lens"
        try:
            lens = read_lens(camera.lens.path, camera.lens.camera)
        except InputError as exc:
            raise _key_error(config, key, exc) from None
        pixel = pixels[camera.name]
        if lens.dlt is not None:
            out[camera.station] = DLTCamera(np.asarray(lens.dlt.b), lens.dlt.distortion, pixel)
        else:
            assert lens.interior is not None
            station = room.layout.station(camera.station)
            out[camera.station] = Camera(lens.interior, station.exterior(), pixel)
    return out
