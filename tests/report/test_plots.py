"""The PNG plots: residual vectors per camera and the monitoring trace."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from spg.errors import InputError
from spg.report import monitoring_plot, residual_plot
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    SpyInterlock,
    make_cameras,
    reference,
    rig,
    shift,
)


def _png(path):
    with Image.open(path) as im:
        assert im.format == "PNG"
        return im.size, np.asarray(im.convert("L"))


def test_residual_plot_has_one_panel_per_camera(records, tmp_path):
    cals = [records.store.calibration(i) for i in records.calibrations]
    out = residual_plot(cals, tmp_path / "res" / "residuals.png")
    (w, h), pixels = _png(out)
    assert w > 2.5 * h  # three panels side by side
    assert pixels.std() > 5  # something was drawn
    one = residual_plot(cals[:1], tmp_path / "one.png", magnification=500)
    assert _png(one)[0][0] < w


def test_residual_plot_refusals(records, tmp_path):
    cal = records.store.calibration(records.calibrations[0])
    with pytest.raises(InputError, match="PNG"):
        residual_plot([cal], tmp_path / "r.jpg")
    with pytest.raises(InputError, match="no calibration"):
        residual_plot([], tmp_path / "r.png")


def test_monitoring_plot_from_the_records(records, tmp_path):
    store = records.store
    rec = store.monitoring(records.monitoring)
    out = monitoring_plot(
        store.frames(records.monitoring),
        rec.tolerance_mm,
        tmp_path / "trace.png",
        beam_off_frame=rec.summary.beam_off_frame,
    )
    (w, h), pixels = _png(out)
    assert w > h and pixels.std() > 5


def test_monitoring_plot_from_a_summary_with_truth(tmp_path):
    cameras = make_cameras()
    r, source = rig(shift(np.array([2.5, 0.0, 0.0]), start=15, ramp=5), cameras=cameras)
    s = run_monitoring(
        r,
        SpyInterlock(),
        cameras,
        reference(),
        THRESHOLDS,
        permit_reason="plot",
        settings=MonitoringSettings(max_frames=100, frame_interval_s=INTERVAL_S),
        truth=source.truth,
    )
    out = monitoring_plot(
        s.trace,
        2.0,
        tmp_path / "summary.png",
        beam_off_frame=s.beam_off_frame,
        movement_frame=s.movement_frame,
    )
    assert _png(out)[0][0] > 0
    empty = s.trace.__class__(*(getattr(s.trace, f)[:0] for f in s.trace.__dataclass_fields__))
    with pytest.raises(InputError, match="no frames"):
        monitoring_plot(empty, 2.0, tmp_path / "empty.png")
