"""Shared steps of the stages: capture and search an image, predict where known targets appear.

Every stage (§8.1.3, §8.3 (v), §8.4.1) thresholds, captures and searches the images the same way;
calibration and the system check then predict where known targets must appear (§8.1.2, §8.3
(iii)).  These helpers keep that in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from spg.devices.protocols import Frame
from spg.geometry.camera import ProjectiveCamera, camera_centre
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray
from spg.identify.predicted import Prediction, predict_pixels
from spg.imaging.detect import Detection, DetectOptions, detect
from spg.imaging.search import SizeGate
from spg.imaging.threshold import ThresholdMethod
from spg.room.elements import TargetSet

__all__ = ["Capture", "capture", "dominant_shift", "predict_facing"]

#: Targets seen more obliquely than this are not predicted (§6.3: beyond ~70° a retro-target is
#: too dim and too foreshortened to be found); a little beyond the simulator's 70°.
MAX_INCIDENCE_DEG = 75.0


@dataclass(frozen=True)
class Capture:
    """One camera's image, searched (§4.3.1).

    Attributes
    ----------
    camera : str
    frame_number : int
    threshold : int
        The threshold used.
    threshold_source : str
        ``"given"`` (kept from the last determination or the camera's default) or ``"otsu"``.
    detection : Detection
        The targets found, pixel centres ``detection.targets.xy``.
    image_mm : (K, 2) ndarray
        The same centres in image mm (Eq. 2.52-2.53).
    """

    camera: str
    frame_number: int
    threshold: int
    threshold_source: str
    detection: Detection
    image_mm: FloatArray

    @property
    def pixel(self) -> FloatArray:
        """``(K, 2)`` detected centres, pixel ``(column, row)``."""
        return np.asarray(self.detection.targets.xy, dtype=np.float64)


def capture(
    frame: Frame,
    raster: PixelGeometry,
    threshold: int | None,
    size_px: tuple[int, int],
) -> Capture:
    """Threshold and search one frame (§8.1.3).

    Parameters
    ----------
    frame : Frame
    raster : PixelGeometry
        The camera's raster, for the image-mm coordinates.
    threshold : int or None
        The threshold; ``None`` suggests one from the image (Otsu).
    size_px : (int, int)
        Smallest and largest accepted target extent, pixels.
    """
    lo, hi = size_px
    options = DetectOptions(
        threshold=threshold, auto=ThresholdMethod.OTSU, gate=SizeGate(lo, lo, hi, hi)
    )
    found = detect(np.asarray(frame.image), options)
    xy = np.asarray(found.targets.xy, dtype=np.float64).reshape(-1, 2)
    image_mm = raster.to_image_mm(xy) if len(xy) else np.zeros((0, 2))
    return Capture(
        frame.camera, frame.frame_number, found.threshold, found.threshold_source, found, image_mm
    )


def predict_facing(
    camera: ProjectiveCamera,
    raster: PixelGeometry,
    targets: TargetSet,
    *,
    margin_px: float = 2.0,
    max_incidence_deg: float = MAX_INCIDENCE_DEG,
) -> Prediction:
    """Predicted pixel positions of the targets facing the camera (§8.1.2: the circles).

    :func:`spg.identify.predicted.predict_pixels` keeps the targets in front of the camera and
    inside the image; a target on the far side of the control frame also projects into the
    image, but it faces away and is never seen, so it must not be predicted (it would compete
    with the visible target in front of it).  Targets whose normal is more than
    ``max_incidence_deg`` from the line of sight go to ``hidden``.
    """
    centre = camera_centre(camera.projection_matrix)
    to_camera = centre - targets.points
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    cosine = np.einsum("ij,ij->i", to_camera, targets.normals)
    facing = cosine >= np.cos(np.radians(max_incidence_deg))
    ids = np.asarray(targets.ids)
    kept = predict_pixels(
        camera, raster, targets.points[facing], ids[facing].tolist(), margin_px=margin_px
    )
    away = tuple(str(i) for i in ids[~facing])
    hidden = tuple(i for i in targets.ids if i in set(kept.hidden) | set(away))
    return Prediction(kept.ids, kept.pixel, hidden)


def dominant_shift(detected_px: ArrayLike, predicted_px: ArrayLike, gate_px: float) -> FloatArray:
    """The image shift that brings most predictions onto a detection, pixels.

    A camera's first calibration predicts from the station's nominal geometry, which is off by
    the mounting error: mostly a pan and tilt, i.e. a shift of the whole pattern by tens of
    pixels.  Every detection-minus-prediction difference is a candidate; the one that puts the
    most predictions within ``gate_px`` of a detection wins (ties: the smaller sum of distances)
    and is refined to the median of the differences it matched.

    Returns
    -------
    (2,) ndarray
        The shift to add to the predictions; zero when nothing matches.
    """
    det = np.asarray(detected_px, dtype=np.float64).reshape(-1, 2)
    pred = np.asarray(predicted_px, dtype=np.float64).reshape(-1, 2)
    if not len(det) or not len(pred):
        return np.zeros(2)
    tree = cKDTree(det)
    candidates = (det[:, None, :] - pred[None, :, :]).reshape(-1, 2)
    best = (0, np.inf, np.zeros(2))
    for shift in candidates:
        distance, _ = tree.query(pred + shift, distance_upper_bound=gate_px)
        hit = np.isfinite(distance)
        count = int(hit.sum())
        total = float(distance[hit].sum())
        if count > best[0] or (count == best[0] and total < best[1]):
            best = (count, total, shift)
    if best[0] == 0:
        return np.zeros(2)
    distance, index = tree.query(pred + best[2], distance_upper_bound=gate_px)
    hit = np.isfinite(distance)
    return np.median(det[index[hit]] - pred[hit], axis=0)
