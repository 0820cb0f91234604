"""``spg intersect``, ``spg transform`` and ``spg align``: the photogrammetric core on files.

* ``intersect`` — least-squares intersection of targets from two or more calibrated cameras
  (§8.1.5, §8.3), optionally checked against surveyed control (§9.1, Fig. 9.4);
* ``transform`` — the 7-parameter similarity between two point sets (Eq. 8.1-8.2, §8.4.2), with
  further points (tumour, entry) carried across with their standard deviations;
* ``align`` — translations and rotations that put tumour and entry point on the beam line
  (Eq. 8.3-8.8) and the collimator angle (§8.4.5).

Each command parses its arguments, calls one function of :mod:`spg.workflow.core_tasks` (or
the geometry) and prints one JSON object of :mod:`spg.report.core` (``--json``) or a readable
report in the style of the thesis' Appendix B.  Bad input raises
:class:`~spg.errors.InputError`; :func:`spg.cli.main` turns it into one line and exit status 2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from spg.cli._options import JsonOption
from spg.cli._render import console, emit_json, err_console
from spg.cli.app import app

if TYPE_CHECKING:
    from spg.geometry.alignment import Alignment
    from spg.workflow.core_tasks import IntersectRun, TransformRun


def _fmt(value: float | None, digits: int = 4) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


# ---------------------------------------------------------------------------------------------
# intersect


def _intersect_report(run: IntersectRun) -> None:
    from rich.table import Table

    ids, result, checked, check = run.ids, run.result, run.checked, run.check
    table = Table(title="Intersected targets (mm)", title_justify="left")
    for name in ("id", "X", "Y", "Z", "sX", "sY", "sZ", "rays", "sigma0"):
        table.add_column(name, justify="right")
    for k, pid in enumerate(ids):
        p, s = result.points[k], result.std[k]
        if result.intersected[k]:
            table.add_row(
                pid,
                *(f"{v:.3f}" for v in p),
                *(f"{v:.3f}" for v in s),
                str(result.rays[k]),
                _fmt(float(result.sigma0[k]), 5),
            )
        else:
            table.add_row(
                pid,
                result.status[k].value.replace("_", " "),
                "",
                "",
                "",
                "",
                "",
                str(result.rays[k]),
                "-",
            )
    console.print(table)
    if checked is None:
        return
    if check is None:
        console.print("check: no target was intersected")
        return
    table = Table(
        title="Discrepancies, intersected − surveyed (mm)", title_justify="left", show_footer=True
    )
    table.add_column("target", footer="RMSE", justify="right")
    for j, name in enumerate(("dX", "dY", "dZ")):
        table.add_column(name, footer=f"{check.rmse[j]:.2f}", justify="right")
    table.add_column("vector", footer=f"{check.rmse_vector:.2f}", justify="right")
    for pid, d, v in zip(checked, check.discrepancies, check.vector, strict=True):
        table.add_row(pid, f"{d[0]:.2f}", f"{d[1]:.2f}", f"{d[2]:.2f}", f"{v:.2f}")
    console.print(table)


@app.command("intersect")
def intersect_command(
    camera: Annotated[
        list[Path],
        typer.Option(
            "--camera",
            help="CAL.json OBS: a calibration file followed by its observation file "
            "(id column row, pixels); repeat for every camera.",
            dir_okay=False,
        ),
    ],
    observations: Annotated[
        list[Path],
        typer.Argument(
            metavar="OBS", help="The observation file after each --camera CAL.json.", dir_okay=False
        ),
    ],
    check: Annotated[
        Path | None,
        typer.Option(
            "--check", help="Surveyed control (id X Y Z, mm) to compare with.", dir_okay=False
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Intersect targets seen by two or more calibrated cameras (§8.1.5, §8.3)."""
    from spg.report.core import intersect_json
    from spg.workflow.core_tasks import intersect_files

    run = intersect_files(camera, observations, check)
    if json_output:
        emit_json(intersect_json(run.ids, run.result, run.checked, run.check))
    else:
        _intersect_report(run)
    if not run.result.intersected.any():
        # Like a rejected calibration: the report is printed, but nothing usable came out.
        err_console.print("spg: no target could be intersected (see the status of each target)")
        raise typer.Exit(1)


# ---------------------------------------------------------------------------------------------
# transform


def _transform_report(run: TransformRun) -> None:
    import numpy as np
    from rich.table import Table

    from spg.geometry.similarity import ScaleMode

    fit, moved, moved_ids = run.fit, run.moved, run.moved_ids
    mode = "free" if fit.scale_mode is ScaleMode.FREE else "held fixed"
    console.print(
        f"[bold]Three-dimensional similarity transformation[/bold] (Rodrigues parameters), "
        f"{len(fit.ids)} common points, scale {mode}",
        soft_wrap=True,
    )
    table = Table(title="Transformation parameters", title_justify="left")
    for name in ("parameter", "value", "std"):
        table.add_column(name, justify="right")
    table.add_row("scale", f"{fit.scale:.8f}", f"{fit.scale_std:.8f}")
    for name, v, s in zip("abc", fit.rodrigues, fit.rodrigues_std, strict=True):
        table.add_row(name, f"{v:.8f}", _fmt(float(s), 8))
    for name, v, s in zip(("tX", "tY", "tZ"), fit.translation, fit.translation_std, strict=True):
        table.add_row(name + " (mm)", f"{v:.4f}", f"{s:.4f}")
    console.print(table)
    console.print(
        "rotation matrix:\n"
        + "\n".join("  " + "  ".join(f"{v: .9f}" for v in row) for row in fit.rotation)
    )
    w = np.asarray(fit.snooping.w).reshape(-1, 3)
    table = Table(title="Residuals, transformed − observed (mm)", title_justify="left")
    for name in ("id", "vx", "vy", "vz", "|v|", "max |w|"):
        table.add_column(name, justify="right")
    for k, pid in enumerate(fit.ids):
        v = fit.residuals[k]
        table.add_row(
            pid,
            *(f"{c:.3f}" for c in v),
            f"{fit.discrepancies[k]:.3f}",
            f"{np.abs(w[k]).max():.2f}",
        )
    console.print(table)
    console.print(
        f"sigma0 = {_fmt(fit.sigma0)} mm, degrees of freedom = {fit.dof}, "
        f"iterations = {fit.iterations}, mean discrepancy vector = {fit.mean_discrepancy:.3f} mm",
        soft_wrap=True,
    )
    console.print(f"data snooping: {fit.snooping.test}", soft_wrap=True)
    for s in fit.suspects:
        console.print(f"  suspect: point {s.id} {s.axis}, w = {s.w:.2f}")
    if moved is not None:
        table = Table(title=f"Transformed points ({moved.frame}, mm)", title_justify="left")
        for name in ("id", "X", "Y", "Z", "sX", "sY", "sZ"):
            table.add_column(name, justify="right")
        for pid, p, s in zip(moved_ids, moved.points, moved.std, strict=True):
            table.add_row(pid, *(f"{c:.3f}" for c in p), *(f"{c:.3f}" for c in s))
        console.print(table)


@app.command("transform")
def transform_command(
    old: Annotated[
        Path,
        typer.Option(
            "--from", help="Points in the old frame, e.g. scan (id X Y Z, mm).", dir_okay=False
        ),
    ],
    new: Annotated[
        Path,
        typer.Option(
            "--to",
            help="The same points in the new frame, e.g. beam (id X Y Z, mm).",
            dir_okay=False,
        ),
    ],
    fixed_scale: Annotated[
        bool, typer.Option("--fixed-scale", help="Hold the scale at 1 (6 parameters).")
    ] = False,
    apply: Annotated[
        Path | None,
        typer.Option(
            "--apply", help="Further old-frame points to transform (tumour, entry).", dir_okay=False
        ),
    ] = None,
    sigma: Annotated[
        float | None,
        typer.Option(
            "--sigma",
            help="A-priori std of the new coordinates, mm: Baarda's test instead of Pope's "
            "(needed to name two swapped targets, which inflate sigma0).",
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Fit new = t + s·R·old to common points (Eq. 8.1-8.2) and transform further points."""
    from spg.report.core import transform_json
    from spg.workflow.core_tasks import transform_files

    run = transform_files(old, new, fixed_scale=fixed_scale, apply=apply, sigma=sigma)
    if json_output:
        emit_json(transform_json(run.fit, run.moved, run.moved_ids))
    else:
        _transform_report(run)


# ---------------------------------------------------------------------------------------------
# align


def _align_report(result: Alignment) -> None:
    from rich.table import Table

    t = result.translation
    console.print("[bold]Alignment with the beam[/bold] (beam frame; degrees right-handed)")
    table = Table(title_justify="left")
    for name in ("quantity", "chair (5 axes)", "couch (6 axes)"):
        table.add_column(name, justify="right")
    t6 = result.six_dof.translation
    for k, axis in enumerate("XYZ"):
        table.add_row(f"{axis} translation (mm)", f"{t[k]:.3f}", f"{t6[k]:.3f}")
    table.add_row("alpha about +Y (deg)", f"{result.alpha_deg:.4f}", f"{result.alpha_deg:.4f}")
    table.add_row("beta about +X (deg)", f"{result.beta_deg:.4f}", f"{result.beta_deg:.4f}")
    table.add_row("gamma about +Z (deg)", "0.0000", f"{result.gamma_deg:.4f}")
    console.print(table)
    e = result.entry_after
    console.print(
        f"tumour-entry distance d = {result.distance:.3f} mm; entry point after the motion "
        f"({e[0]:.3f}, {e[1]:.3f}, {e[2]:.3f}) mm",
        soft_wrap=True,
    )
    if result.collimator_deg is None:
        console.print("collimator angle: no second tumour point given")
    else:
        console.print(
            f"collimator angle lambda = {result.collimator_deg:.4f} deg (counter-clockwise "
            "from vertical, seen from the beam delivery system; 0 after the 6-axis motion)",
            soft_wrap=True,
        )


@app.command("align")
def align_command(
    tumour: Annotated[
        tuple[float, float, float],
        typer.Option("--tumour", help="X Y Z of the tumour point, beam frame, mm."),
    ],
    entry: Annotated[
        tuple[float, float, float],
        typer.Option("--entry", help="X Y Z of the entry point, beam frame, mm."),
    ],
    second_tumour_point: Annotated[
        tuple[float, float, float] | None,
        typer.Option("--second-tumour-point", help="X Y Z on the tumour axis (collimator)."),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Translations and rotations that put tumour and entry point on the beam (Eq. 8.3-8.8)."""
    from spg.geometry.alignment import align
    from spg.report.core import align_json

    result = align(tumour, entry, second_tumour_point)
    if json_output:
        emit_json(align_json(result))
    else:
        _align_report(result)
