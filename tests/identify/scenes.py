"""Synthetic three-camera scenes of known truth for the identification tests.

Three 512×512 cameras (6.0 × 4.5 mm chip, c = −25 mm) at 2.5–3 m look at the origin, where a
handful of head targets lie within ~100 mm.  Detections are the true projections plus pixel noise,
in a shuffled order, optionally with spurious detections and with targets dropped from a view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry

RASTER = PixelGeometry.from_chip(6.0, 4.5, 512, 512)


def make_cameras(distorted: bool = True) -> list[Camera]:
    """Three cameras around the origin (Z up), one with a little radial distortion."""
    stations = [
        ((2600.0, -1500.0, -300.0), None),
        ((2600.0, 250.0, 1100.0), BrownDistortion(k1=4e-4) if distorted else None),
        ((1700.0, 2100.0, 200.0), None),
    ]
    up = (0.0, 0.0, 1.0)
    return [
        Camera(Interior(-25.0, 0.01, -0.02, dist), Exterior.look_at(c, (0, 0, 0), up), RASTER)
        for c, dist in stations
    ]


def head_targets(rng: np.random.Generator, n: int = 7, radius: float = 90.0) -> np.ndarray:
    """``n`` targets on the camera-facing side of a ~90 mm sphere, at least 25 mm apart."""
    out: list[np.ndarray] = []
    while len(out) < n:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if d[0] < 0.2:  # keep to the side the cameras see
            continue
        p = radius * rng.uniform(0.85, 1.0) * d
        if all(np.linalg.norm(p - q) > 25.0 for q in out):
            out.append(p)
    return np.array(out)


@dataclass(frozen=True)
class Scene:
    cameras: list[Camera]
    targets: np.ndarray  # (T, 3) mm
    pixel: list[np.ndarray]  # per camera (N_i, 2) detected pixel (col, row)
    image_mm: list[np.ndarray]  # per camera (N_i, 2) observed image mm
    truth: list[np.ndarray]  # per camera (N_i,) target index, −1 for a spurious detection

    def detection_of(self, camera: int, target: int) -> int | None:
        hits = np.flatnonzero(self.truth[camera] == target)
        return int(hits[0]) if len(hits) else None


def build_scene(
    seed: int,
    *,
    n_targets: int = 7,
    spurious: int = 0,
    hidden: dict[int, list[int]] | None = None,
    noise_px: float = 0.1,
    cameras: list[Camera] | None = None,
    targets: np.ndarray | None = None,
    extra_pixel: dict[int, np.ndarray] | None = None,
) -> Scene:
    """A scene: ``hidden`` maps camera → target indices not detected there; ``extra_pixel`` adds
    given spurious pixel positions per camera (after the random ones)."""
    rng = np.random.default_rng(seed)
    cams = cameras if cameras is not None else make_cameras()
    X = targets if targets is not None else head_targets(rng, n_targets)
    hidden = hidden or {}
    extra_pixel = extra_pixel or {}
    pixel, image, truth = [], [], []
    for i, cam in enumerate(cams):
        keep = [t for t in range(len(X)) if t not in hidden.get(i, [])]
        px = cam.project_pixel(X[keep]) + rng.normal(scale=noise_px, size=(len(keep), 2))
        labels = list(keep)
        if spurious:
            px = np.vstack([px, rng.uniform(20, 492, size=(spurious, 2))])
            labels += [-1] * spurious
        if i in extra_pixel:
            px = np.vstack([px, extra_pixel[i]])
            labels += [-1] * len(extra_pixel[i])
        order = rng.permutation(len(px))
        px = px[order]
        pixel.append(px)
        image.append(RASTER.to_image_mm(px))
        truth.append(np.array(labels, dtype=int)[order])
    return Scene(cams, X, pixel, image, truth)
