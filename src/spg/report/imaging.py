"""The JSON documents of ``spg detect`` and ``spg render``; positions in pixels (column, row)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from spg.imaging.detect import Detection
from spg.imaging.render_types import Rendering
from spg.imaging.scene import Scene

__all__ = ["detection_json", "render_json"]


def detection_json(result: Detection, image: Path) -> dict[str, Any]:
    """The ``spg detect --json`` object: the detection and the file it was made on."""
    out = result.as_dict()
    out["file"] = str(image)
    return out


def render_json(image: Path, scene: Scene, rendering: Rendering) -> dict[str, Any]:
    """The ``spg render --json`` object: the image written, its size, the seed and each target's
    imaged centre, projected centre and visibility.
    """
    t = rendering.truth
    return {
        "image": str(image),
        "width": int(rendering.image.shape[1]),
        "height": int(rendering.image.shape[0]),
        "seed": scene.seed,
        "targets": [
            {
                "id": i,
                "x": float(t.ellipse_px[k, 0]),
                "y": float(t.ellipse_px[k, 1]),
                "projected_x": float(t.projected_px[k, 0]),
                "projected_y": float(t.projected_px[k, 1]),
                "visible": bool(t.visible[k]),
            }
            for k, i in enumerate(t.ids)
        ],
    }
