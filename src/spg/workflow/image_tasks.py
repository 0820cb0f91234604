"""Images on files: what ``spg detect`` and ``spg render`` do between parsing and printing.

Reading and writing the images goes through :mod:`spg.imaging.io`, the truth file through
:mod:`spg.formats.points`; bad input raises :class:`~spg.errors.InputError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.formats.points import write_points
from spg.imaging.detect import Detection, DetectOptions, detect
from spg.imaging.io import load_scene, read_grey, write_grey, write_rgb
from spg.imaging.overlay import draw_overlay
from spg.imaging.render_types import Rendering
from spg.imaging.scene import Scene, render_scene
from spg.imaging.threshold import binary_view

__all__ = ["RenderRun", "detect_file", "render_file"]


def detect_file(
    image: Path,
    *,
    overlay: Path | None = None,
    binary: Path | None = None,
    **options: Any,
) -> Detection:
    """Find and centre the targets on a grey image file (§4.2.3, §4.3.1).

    Parameters
    ----------
    image : Path
        An 8-bit grey image (PNG, TIFF, PGM …).
    overlay : Path, optional
        Also write circles and numbers over the image.
    binary : Path, optional
        Also write the thresholded (binary) view.
    **options
        The fields of :class:`~spg.imaging.detect.DetectOptions` (checked after the image is
        read, so an unreadable image is reported first).
    """
    grey = read_grey(image)
    settings = DetectOptions(**options)
    result = detect(grey, settings)
    targets = result.targets
    if overlay is not None:
        names = [str(i + 1) for i in range(len(targets))]
        write_rgb(
            overlay,
            draw_overlay(
                grey, targets.xy, names, boxes=result.rejected if len(result.rejected) else None
            ),
        )
    if binary is not None:
        write_grey(binary, binary_view(grey, result.threshold, settings.polarity))
    return result


@dataclass(frozen=True, eq=False)
class RenderRun:
    """A scene rendered to an image file.

    Attributes
    ----------
    image : Path
        The image written.
    scene : Scene
    rendering : Rendering
    visible : dict of str to (2,) ndarray
        The centre (column, row; pixels) of each visible target's image.
    """

    image: Path
    scene: Scene
    rendering: Rendering
    visible: dict[str, np.ndarray]


def render_file(scene: Path, out: Path, truth: Path | None = None) -> RenderRun:
    """Render the scene file ``scene`` through its camera into ``out`` (8-bit grey).

    Parameters
    ----------
    scene : Path
        Scene file (JSON, see docs/IMAGING.md).
    out : Path
        Image to write.
    truth : Path, optional
        Also write ``id column row`` of each visible target.
    """
    parsed = load_scene(scene)
    rendering = render_scene(parsed)
    write_grey(out, rendering.image)
    t = rendering.truth
    visible = {i: t.ellipse_px[k] for k, i in enumerate(t.ids) if t.visible[k]}
    if truth is not None:
        try:
            write_points(truth, visible)
        except OSError as exc:
            raise InputError(f"cannot write the file: {exc}", source=str(truth)) from None
    return RenderRun(out, parsed, rendering, visible)
