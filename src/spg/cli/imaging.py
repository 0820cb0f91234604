"""``spg detect`` (find and centre targets on an image) and ``spg render`` (draw a scene).

Each parses its options, calls one function of :mod:`spg.workflow.image_tasks` and prints the
JSON of :mod:`spg.report.imaging` (``--json``) or a short report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from spg.cli._options import JsonObjectOption
from spg.cli._render import console, emit_json
from spg.cli.app import app
from spg.errors import InputError
from spg.imaging.methods import Polarity, RefineMethod, SearchMethod, ThresholdMethod


@app.command("detect")
def detect_command(
    image: Annotated[Path, typer.Argument(help="8-bit grey image (PNG, TIFF, PGM …).")],
    threshold: Annotated[
        int | None, typer.Option("--threshold", "-t", help="Grey level t, 0-255 (target ≥ t).")
    ] = None,
    auto_threshold: Annotated[
        bool, typer.Option("--auto-threshold", help="Suggest t from the image (the default).")
    ] = False,
    auto_method: Annotated[
        ThresholdMethod, typer.Option("--auto-method", help="How to suggest t.")
    ] = ThresholdMethod.PLATEAU,
    polarity: Annotated[
        Polarity, typer.Option("--polarity", help="Targets brighter or darker than the surround.")
    ] = Polarity.BRIGHT,
    min_size: Annotated[
        tuple[int, int], typer.Option("--min-size", help="Smallest extent W H, pixels.")
    ] = (1, 1),
    max_size: Annotated[
        tuple[int, int] | None, typer.Option("--max-size", help="Largest extent W H, pixels.")
    ] = None,
    method: Annotated[
        SearchMethod,
        typer.Option("--method", help="The thesis' chain code, or a fast path (same targets)."),
    ] = SearchMethod.CONTOURS,
    refine: Annotated[
        RefineMethod, typer.Option("--refine", help="Least-squares refinement of the centres.")
    ] = RefineMethod.NONE,
    overlay: Annotated[
        Path | None, typer.Option("--overlay", help="Write circles and numbers over the image.")
    ] = None,
    binary: Annotated[
        Path | None, typer.Option("--binary", help="Write the thresholded (binary) view.")
    ] = None,
    json_output: JsonObjectOption = False,
) -> None:
    """Find and centre the targets on a grey image (thesis §4.2.3, §4.3.1).

    Positions are (x, y) = (column, row) in pixels, the centre of the top-left pixel at (0, 0).
    """
    from rich.table import Table

    from spg.imaging.search import SizeGate  # OpenCV, SciPy: only when an image is read
    from spg.report.imaging import detection_json
    from spg.workflow.image_tasks import detect_file

    if threshold is not None and auto_threshold:
        raise InputError("give --threshold or --auto-threshold, not both", field="threshold")
    try:
        gate = SizeGate.from_sizes(min_size, max_size)
    except InputError as exc:
        option = "--min-size" if (exc.field or "").startswith("min") else "--max-size"
        raise InputError(f"{exc.field} {exc.detail}", field=option) from None
    result = detect_file(
        image,
        overlay=overlay,
        binary=binary,
        threshold=threshold,
        auto=auto_method,
        polarity=polarity,
        gate=gate,
        method=method,
        refine=refine,
    )
    targets = result.targets
    if json_output:
        emit_json(detection_json(result, image))
        return
    console.print(
        f"{image}: {len(targets)} targets at threshold {result.threshold} "
        f"({result.threshold_source}), {result.method.value} search, "
        f"{len(result.rejected)} rejected by size",
        soft_wrap=True,
    )
    if len(targets):
        table = Table("#", "x", "y", "w", "h", "area", "sum", "peak", "flags")
        for i, t in enumerate(targets, start=1):
            table.add_row(
                str(i),
                f"{t.x:.3f}",
                f"{t.y:.3f}",
                str(t.width),
                str(t.height),
                str(t.area),
                f"{t.sum:.0f}",
                str(t.peak),
                ",".join(t.flags.names()) + (" refined" if t.refined else ""),
            )
        console.print(table)


@app.command("render")
def render_command(
    scene: Annotated[Path, typer.Argument(help="Scene file (JSON, see docs/IMAGING.md).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Image to write (8-bit grey PNG).")],
    truth: Annotated[
        Path | None,
        typer.Option("--truth", help="Also write 'id column row' of each visible target."),
    ] = None,
    json_output: JsonObjectOption = False,
) -> None:
    """Render a scene of circular retro-reflective targets through its camera."""
    from spg.report.imaging import render_json
    from spg.workflow.image_tasks import render_file

    run = render_file(scene, out, truth)
    if json_output:
        emit_json(render_json(run.image, run.scene, run.rendering))
        return
    rendering, parsed = run.rendering, run.scene
    t = rendering.truth
    visible = run.visible
    console.print(
        f"{out}: {rendering.image.shape[1]} × {rendering.image.shape[0]}, "
        f"{len(visible)} of {len(t.ids)} targets visible (seed {parsed.seed})",
        soft_wrap=True,
    )
