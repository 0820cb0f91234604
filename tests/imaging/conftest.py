"""Shared scenes for the imaging tests: the thesis' camera and the 40-target control frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spg.formats.points import PointTable, read_points
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.imaging.synth import Discs

ROOT = Path(__file__).resolve().parents[2]
_FRAME_FILE = "control_frame_40.txt"


def control_frame_table() -> PointTable:
    """The control frame's coordinates: package data if present, else the shared seed data."""
    for path in (
        ROOT / "src" / "spg" / "data" / _FRAME_FILE,
        ROOT / ".." / "shared" / "data" / _FRAME_FILE,
    ):
        if path.is_file():
            return read_points(path, 3)
    pytest.skip("control_frame_40.txt is not available")


def frame_normals(ids: tuple[str, ...]) -> np.ndarray:
    """Outward normals by face: 1-10 +Z, 11-20 −X, 21-30 −Z, 31-40 +X (the file's header)."""
    out = np.zeros((len(ids), 3))
    for k, i in enumerate(ids):
        n = int(i)
        out[k] = (
            (0, 0, 1)
            if n <= 10
            else (-1, 0, 0)
            if n <= 20
            else (0, 0, -1)
            if n <= 30
            else (1, 0, 0)
        )
    return out


def thesis_camera(
    centre: np.ndarray,
    target: np.ndarray,
    distortion: BrownDistortion | None = None,
    size: tuple[int, int] = (512, 512),
) -> Camera:
    """§8.5's figures: c = 13 mm, 35 µm ≈ 4.5 vertical or 3 horizontal pixels (512 × 512)."""
    pixel = PixelGeometry.centred(0.0117, 0.0078, size[0], size[1])
    return Camera(
        Interior(-13.0, 0.02, -0.015, distortion), Exterior.look_at(centre, target), pixel
    )


@pytest.fixture(scope="session")
def control_frame() -> Discs:
    table = control_frame_table()
    return Discs(table.ids, table.values, frame_normals(table.ids), np.full(len(table), 8.0))


@pytest.fixture(scope="session")
def frame_camera(control_frame: Discs) -> Camera:
    """A camera 3 m from the frame's centre, looking at its front and right faces from above."""
    centre = control_frame.centres.mean(axis=0)
    direction = np.array([1.0, 0.35, 1.0])
    direction /= np.linalg.norm(direction)
    return thesis_camera(centre + 3000.0 * direction, centre, BrownDistortion(k1=1.5e-3, p1=2e-5))
