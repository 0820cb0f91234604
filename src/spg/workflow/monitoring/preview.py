"""One camera's image for the live view, downscaled (§4.2.2; docs/CONSOLE.md, "Live views").

The one downscaling of SPG's live images: the monitoring process makes a :class:`Preview` of the
loop's latest frames (:mod:`spg.workflow.monitoring.process`), and the console of its own rig's
frames when no run holds the cameras (:mod:`spg.console.live`); both encode it the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from spg.devices.protocols import Frame

__all__ = ["Preview"]


@dataclass(frozen=True)
class Preview:
    """One camera's latest image for the live view, downscaled.

    Attributes
    ----------
    camera : str
    frame_number : int
    image : (h, w) ndarray of uint8
        The downscaled image (area-averaged).
    full_size : (int, int)
        The camera's full ``(width, height)``, pixels.
    """

    camera: str
    frame_number: int
    image: np.ndarray
    full_size: tuple[int, int]

    @property
    def scale(self) -> float:
        """Downscaled width ÷ full width (1 when not downscaled)."""
        return self.image.shape[1] / self.full_size[0]

    @classmethod
    def of(cls, frame: Frame, width: int) -> Preview:
        """``frame`` downscaled to at most ``width`` pixels wide (never enlarged).

        Raises
        ------
        ValueError
            For a width below one pixel.
        """
        if width < 1:
            raise ValueError(f"a live image must be at least 1 pixel wide, got {width}")
        image: np.ndarray = np.asarray(frame.image, dtype=np.uint8)
        h, w = image.shape[:2]
        scale = min(1.0, width / w)
        if scale < 1.0:
            size = (max(1, round(w * scale)), max(1, round(h * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        return cls(frame.camera, int(frame.frame_number), image, (w, h))
