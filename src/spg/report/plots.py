"""PNG plots of the records (matplotlib, Agg backend; no display needed).

* :func:`residual_plot` — the residual vectors of calibrations, one panel per camera: each
  control target at its image position with its residual ``v`` magnified (the thesis' vector
  diagrams, Fig. 9.4, 9.7), so a systematic pattern (an unmodelled lens distortion, a moved
  camera) or one gross error is visible at a glance.
* :func:`monitoring_plot` — the monitoring trace (§8.5): the tumour, entry and largest target
  displacements over time against the tolerance, the true displacement when the simulator
  supplied it, and the beam permit underneath, with the frame of the true movement and the
  beam-off marked.

The figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas directly, so no
global pyplot state is touched and the functions are safe in any thread or test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from spg.errors import InputError
from spg.outputs import private_file
from spg.store.records import CalibrationRecord

__all__ = ["TraceLike", "monitoring_plot", "residual_plot"]


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise InputError("plots are written as PNG: give a .png file", source=str(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    with private_file(out, "wb") as handle:
        fig.savefig(handle, format="png", dpi=120)
    return out


def _nice(value: float) -> float:
    """1, 2 or 5 × a power of ten, at most ``value``."""
    if value <= 0 or not math.isfinite(value):
        return 1.0
    power = 10.0 ** math.floor(math.log10(value))
    for step in (5.0, 2.0, 1.0):
        if step * power <= value:
            return step * power
    return power


def residual_plot(
    calibrations: Sequence[CalibrationRecord],
    path: str | Path,
    *,
    magnification: float | None = None,
    title: str | None = None,
) -> Path:
    """Residual vectors of calibrations, one panel per camera, written as a PNG.

    Parameters
    ----------
    calibrations : sequence of CalibrationRecord
        With residuals (rejected calibrations that stopped early have none: refused).
    path : str or Path
        The ``.png`` file to write.
    magnification : float, optional
        How much the residuals are enlarged; default so that the largest is a tenth of the
        largest image extent.
    title : str, optional

    Returns
    -------
    Path
        The file written.
    """
    if not calibrations:
        raise InputError("no calibration to plot", field="calibrations")
    for cal in calibrations:
        if cal.residuals_mm is None or len(cal.point_ids) == 0:
            raise InputError(f"calibration {cal.id} has no residuals to plot", field="calibrations")
    spans = []
    largest = 0.0
    for cal in calibrations:
        xy = np.asarray(cal.image_mm)
        spans.append(float(np.ptp(xy, axis=0).max()) if len(xy) > 1 else 1.0)
        largest = max(largest, float(np.linalg.norm(np.asarray(cal.residuals_mm), axis=1).max()))
    span = max(spans) or 1.0
    scale = (
        magnification
        if magnification is not None
        else (0.1 * span / largest if largest > 0 else 1.0)
    )
    n = len(calibrations)
    fig = Figure(figsize=(4.2 * n, 4.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, cal in zip(axes, calibrations, strict=True):
        xy = np.asarray(cal.image_mm)
        v = np.asarray(cal.residuals_mm)
        ax.scatter(xy[:, 0], xy[:, 1], s=10, color="black", zorder=3)
        ax.quiver(
            xy[:, 0],
            xy[:, 1],
            v[:, 0] * scale,
            v[:, 1] * scale,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="tab:red",
            width=0.006,
            zorder=4,
        )
        for pid, (x, y) in zip(cal.point_ids, xy, strict=True):
            ax.annotate(pid, (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6)
        sigma = "-" if cal.sigma0_mm is None else f"{cal.sigma0_mm * 1e3:.2f} µm"
        state = "accepted" if cal.accepted else "rejected"
        ax.set_title(f"{cal.camera} (station {cal.station}), σ0 {sigma}, {state}", fontsize=9)
        ax.set_xlabel("x (image mm)")
        ax.set_ylabel("y (image mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, linewidth=0.3)
        # A scale bar: a round residual length at the plot's magnification.
        bar_mm = _nice(largest) if largest > 0 else 0.001
        x0, y0 = xy[:, 0].min(), xy[:, 1].min() - 0.08 * span
        ax.plot([x0, x0 + bar_mm * scale], [y0, y0], color="tab:red", linewidth=2)
        ax.annotate(
            f"{bar_mm * 1e3:g} µm",
            (x0, y0),
            xytext=(0, 4),
            textcoords="offset points",
            fontsize=7,
            color="tab:red",
        )
    fig.suptitle(title or f"Image residual vectors (× {scale:.0f})", fontsize=11)
    return _save(fig, path)


class TraceLike(Protocol):
    """What :func:`monitoring_plot` reads: a stored ``FrameTable`` or a ``MonitoringTrace``."""

    @property
    def timestamp_s(self) -> NDArray[np.float64]:
        """Capture times, s."""
        ...

    @property
    def frame(self) -> NDArray[np.int64]:
        """Frame indices."""
        ...

    @property
    def max_displacement_mm(self) -> NDArray[np.float64]:
        """Largest target displacement per frame, mm (NaN: not computed)."""
        ...

    @property
    def tumour_displacement_mm(self) -> NDArray[np.float64]:
        """Tumour displacement per frame, mm."""
        ...

    @property
    def entry_displacement_mm(self) -> NDArray[np.float64]:
        """Entry-point displacement per frame, mm."""
        ...

    @property
    def permit_on(self) -> NDArray[np.bool_]:
        """Beam permit after each frame."""
        ...


def monitoring_plot(
    trace: TraceLike,
    tolerance_mm: float,
    path: str | Path,
    *,
    beam_off_frame: int | None = None,
    movement_frame: int | None = None,
    title: str | None = None,
) -> Path:
    """The monitoring trace as a PNG (see :func:`monitoring_figure`), written to ``path``.

    Returns
    -------
    Path
    """
    fig = monitoring_figure(
        trace,
        tolerance_mm,
        beam_off_frame=beam_off_frame,
        movement_frame=movement_frame,
        title=title,
    )
    return _save(fig, path)


def monitoring_figure(
    trace: TraceLike,
    tolerance_mm: float,
    *,
    beam_off_frame: int | None = None,
    movement_frame: int | None = None,
    title: str | None = None,
) -> Figure:
    """The monitoring trace as a PNG: displacements against the tolerance, and the permit.

    Parameters
    ----------
    trace : FrameTable or MonitoringTrace
        Per-frame figures (a ``MonitoringTrace`` also has ``true_displacement_mm``).
    tolerance_mm : float
    beam_off_frame, movement_frame : int, optional
        Marked with vertical lines, labelled at different heights so neither hides the other.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        The tumour's line is drawn above the others (it is what the beam is aimed at).
    """
    frames = np.asarray(trace.frame)
    if frames.size == 0:
        raise InputError("the monitoring run has no frames to plot", field="trace")
    stamps = np.asarray(trace.timestamp_s, dtype=np.float64)
    t = stamps - stamps[0]
    fig = Figure(figsize=(9.0, 5.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3.0, 1.0))
    top.plot(
        t, trace.tumour_displacement_mm, label="tumour", color="tab:blue", linewidth=1.2, zorder=4
    )
    top.plot(t, trace.entry_displacement_mm, label="entry point", color="tab:green", linewidth=1.0)
    top.plot(t, trace.max_displacement_mm, label="largest target", color="tab:gray", linewidth=0.8)
    true = getattr(trace, "true_displacement_mm", None)
    if true is not None and np.any(np.isfinite(true)):
        top.plot(t, true, label="true (simulator)", color="black", linestyle=":", linewidth=1.0)
    top.axhline(
        tolerance_mm,
        color="tab:red",
        linestyle="--",
        linewidth=1.0,
        label=f"tolerance {tolerance_mm:g} mm",
    )
    top.set_ylabel("displacement (mm)")
    top.set_ylim(bottom=0.0)
    top.grid(True, linewidth=0.3)

    def mark(frame: int | None, label: str, style: str, height: float) -> None:
        if frame is None:
            return
        hit = np.flatnonzero(frames == frame)
        if hit.size == 0:
            return
        for ax in (top, bottom):
            ax.axvline(
                t[hit[0]],
                color="tab:red" if style == "-" else "black",
                linestyle=style,
                linewidth=0.9,
            )
        top.annotate(
            label,
            (t[hit[0]], height),
            xytext=(4, 6),
            textcoords="offset points",
            fontsize=8,
            bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "alpha": 0.8, "lw": 0},
        )

    # The two labels at different heights: the beam-off line often follows the movement by a
    # frame or two, and one label would sit on the other.
    mark(movement_frame, f"true movement (frame {movement_frame})", ":", 0.45 * tolerance_mm)
    mark(beam_off_frame, f"beam off (frame {beam_off_frame})", "-", tolerance_mm)
    top.legend(loc="upper left", fontsize=8)
    on = np.asarray(trace.permit_on, dtype=float)
    bottom.step(t, on, where="post", color="tab:orange")
    bottom.fill_between(t, 0.0, on, step="post", alpha=0.3, color="tab:orange")
    bottom.set_yticks([0.0, 1.0], ["off", "on"])
    bottom.set_ylim(-0.1, 1.2)
    bottom.set_ylabel("beam permit")
    bottom.set_xlabel("time since the first monitored frame (s)")
    bottom.grid(True, linewidth=0.3)
    fig.suptitle(title or f"Monitoring: {frames.size} frames", fontsize=11)
    return fig
