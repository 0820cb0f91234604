"""``spg calibrate``: DLT calibration of one camera from control points and their images (§8.1.5).

Parses the options and calls :func:`spg.workflow.core_tasks.calibrate_files` (which reads the
control file, ``id X Y Z`` mm, and the observation file, ``id column row`` pixels, converts pixels
to image mm, Eq. 2.52-2.53, and calls :func:`spg.geometry.dlt_calibration.calibrate_dlt`), then
prints the result — one JSON object with ``--json``, otherwise a report like the thesis'
Appendix B.  ``--out`` writes the calibration file only when the calibration is accepted.
Exit status 0 when accepted, 1 when rejected (the result is still printed), 2 for bad input.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from spg.cli._options import JsonOption
from spg.cli._render import console, emit_json, err_console
from spg.cli.app import app
from spg.errors import InputError
from spg.geometry.choices import DistortionModel

if TYPE_CHECKING:
    import numpy as np

    from spg.geometry.dlt_calibration import DLTCalibration
    from spg.geometry.pixel import PixelGeometry


def _pixel(
    scale: tuple[float, float], origin: tuple[float, float], size: tuple[int, int] | None
) -> PixelGeometry:
    """The raster; without ``--image-size`` the image is 2·cx × 2·cy pixels (Eq. 2.52-2.53)."""
    from spg.geometry.pixel import MAX_RASTER_SIDE, PixelGeometry

    if size is None:
        if not all(math.isfinite(c) and abs(c) <= MAX_RASTER_SIDE for c in origin):
            raise InputError(
                f"must be finite and within ±{MAX_RASTER_SIDE} pixels, got {origin[0]} {origin[1]}",
                field="--pixel-origin",
            )
        width, height = round(2 * origin[0]), round(2 * origin[1])
        if width <= 0 or height <= 0:
            raise InputError(
                "cannot infer the image size from a pixel origin at or left/above pixel 0; "
                "give --image-size W H",
                field="--image-size",
            )
    else:
        width, height = size
    try:
        return PixelGeometry(
            sh=scale[0], sv=scale[1], cx=origin[0], cy=origin[1], width=width, height=height
        )
    except InputError as exc:
        option = {
            "sh": "--pixel-scale",
            "sv": "--pixel-scale",
            "cx": "--pixel-origin",
            "cy": "--pixel-origin",
        }.get(exc.field or "", "--image-size")
        raise InputError(f"{exc.field} {exc.detail}", field=option) from None


def _fmt(value: float, digits: int = 6) -> str:
    return "-" if not math.isfinite(value) else f"{value:.{digits}g}"


def _report(cal: DLTCalibration, pixel: PixelGeometry, image_mm: dict[str, np.ndarray]) -> None:
    """A readable report in the spirit of the thesis' Appendix B."""
    import numpy as np
    from rich.table import Table

    console.print(
        f"[bold]DLT camera calibration[/bold] — distortion model {cal.distortion.value}, "
        f"{len(cal.ids)} points, aspect ratio sh/sv = {pixel.aspect_ratio:.5f}",
        soft_wrap=True,
    )
    if cal.parameters:
        table = Table(title="Transformation parameters", title_justify="left")
        table.add_column("parameter")
        table.add_column("value", justify="right")
        table.add_column("std", justify="right")
        for name, value in cal.parameters.items():
            table.add_row(name, f"{value:.9e}", _fmt(cal.std.get(name, math.nan), 4))
        console.print(table)
    if cal.camera is not None and cal.parameters:
        dec = cal.camera.decompose()
        i, e = dec.camera.interior, dec.camera.exterior
        console.print(
            f"interior: c = {i.c:.4f} mm, xp = {i.xp:.4f} mm, yp = {i.yp:.4f} mm, "
            f"aspect = {dec.aspect:.5f}, skew = {dec.skew:.2e}",
            soft_wrap=True,
        )
        console.print(
            f"exterior: Xc = {e.Xc:.2f}, Yc = {e.Yc:.2f}, Zc = {e.Zc:.2f} mm, "
            f"omega = {math.degrees(e.omega):.4f}, kappa = {math.degrees(e.kappa):.4f}, "
            f"phi = {math.degrees(e.phi):.4f} deg",
            soft_wrap=True,
        )
    if np.all(np.isfinite(cal.residuals)) and cal.ids:
        table = Table(title="Image coordinates and residuals (mm)", title_justify="left")
        for name in ("id", "x", "y", "vx", "vy", "wx", "wy"):
            table.add_column(name, justify="right")
        for k, pid in enumerate(cal.ids):
            x, y = image_mm[pid]
            table.add_row(
                pid,
                f"{x:.4f}",
                f"{y:.4f}",
                f"{cal.residuals[k, 0]:.4f}",
                f"{cal.residuals[k, 1]:.4f}",
                f"{cal.w[k, 0]:.2f}",
                f"{cal.w[k, 1]:.2f}",
            )
        console.print(table)
    console.print(
        f"sigma0 = {_fmt(cal.sigma0, 4)} mm, degrees of freedom = {cal.dof}, "
        f"iterations = {cal.iterations}, condition number = {_fmt(cal.condition, 3)}",
        soft_wrap=True,
    )
    if cal.test:
        console.print(f"data snooping: {cal.test}", soft_wrap=True)
    for s in cal.suspects:
        console.print(f"  suspect: point {s.id} {s.axis}, w = {s.w:.2f}")
    if cal.removed:
        console.print(f"removed as gross errors: {', '.join(cal.removed)}")
    elif cal.gross_errors:
        console.print(f"gross error suspected: {', '.join(cal.gross_errors)}")
    if cal.accepted:
        console.print("[bold green]ACCEPTED[/bold green]")
    else:
        console.print(f"[bold red]REJECTED[/bold red]: {cal.reason}", soft_wrap=True)


@app.command("calibrate")
def calibrate_command(
    control: Annotated[
        Path, typer.Option("--control", help="Control points: id X Y Z (mm).", dir_okay=False)
    ],
    observations: Annotated[
        Path,
        typer.Option(
            "--observations", help="Observed targets: id column row (pixels).", dir_okay=False
        ),
    ],
    pixel_scale: Annotated[
        tuple[float, float],
        typer.Option("--pixel-scale", help="SH SV: image-pixel size in mm (Eq. 2.52-2.53)."),
    ],
    pixel_origin: Annotated[
        tuple[float, float],
        typer.Option("--pixel-origin", help="CX CY: pixel (column, row) of the image origin."),
    ],
    image_size: Annotated[
        tuple[int, int] | None,
        typer.Option("--image-size", help="W H in pixels (default 2·CX × 2·CY)."),
    ] = None,
    distortion: Annotated[
        DistortionModel,
        typer.Option("--distortion", help="Additional parameters to estimate (Eq. 2.45)."),
    ] = DistortionModel.NONE,
    initial: Annotated[
        Path | None,
        typer.Option(
            "--initial", help="Previous calibration: provisional values (§8.1.5).", dir_okay=False
        ),
    ] = None,
    sigma0_limit: Annotated[
        float, typer.Option("--sigma0-limit", help="Largest acceptable sigma0, mm.")
    ] = 0.010,
    remove_gross_errors: Annotated[
        bool,
        typer.Option(
            "--remove-gross-errors", help="Remove the worst suspect and re-adjust until none."
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Write the calibration file (only if accepted).", dir_okay=False
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Calibrate one camera by the DLT (Eq. 2.50-2.51); exit 1 when the result is rejected."""
    from spg.report.core import calibration_json
    from spg.workflow.core_tasks import calibrate_files

    pixel = _pixel(pixel_scale, pixel_origin, image_size)
    run = calibrate_files(
        control,
        observations,
        pixel,
        distortion=distortion,
        initial=initial,
        sigma0_limit=sigma0_limit,
        remove_gross_errors=remove_gross_errors,
        out=out,
    )
    cal = run.calibration
    if json_output:
        emit_json(calibration_json(cal, pixel, out))
    else:
        _report(cal, pixel, run.image_mm)
        if out is not None:
            console.print(f"calibration written to {out}" if cal.accepted else f"{out} not written")
    if out is not None and not cal.accepted:
        err_console.print(
            f"spg: calibration rejected, {out} not written: {cal.reason}", soft_wrap=True
        )
    raise typer.Exit(0 if cal.accepted else 1)
