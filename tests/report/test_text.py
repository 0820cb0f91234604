"""The thesis-style text reports, made from the stored records."""

from __future__ import annotations

from spg.report import (
    calibration_check_report,
    calibration_report,
    monitoring_report,
    system_check_report,
    transformation_report,
)


def test_calibration_report_lists_parameters_orientation_and_residuals(records):
    rec = records.store.calibration(records.calibrations[0])
    text = calibration_report(rec)
    assert text.startswith(f"DLT calibration {rec.id}: camera cam1, station 1\n")
    for name in ("b11", "b24", "b33"):
        assert f"\n{name} " in text
    assert "principal distance c" in text and "-25.0000 mm" in text  # the scene's 25 mm lens
    assert "F3" in text and "+0.0120" in text and "-0.0090" in text  # the large residual
    assert "largest residual 0.0120 mm" in text
    assert "sigma0 (a posteriori) : 0.00210 mm" in text
    assert "result          : ACCEPTED" in text
    assert text.endswith("\n") and not text.endswith("\n\n")


def test_calibration_check_report_names_cameras(records):
    store = records.store
    check = store.calibration_check(records.check)
    cals = {i: store.calibration(i) for i in records.calibrations}
    text = calibration_check_report(check, cals)
    assert f"{records.calibrations[1]} (cam2)" in text
    assert "F3      -0.300  +0.200  +0.100  0.374" in text
    assert "RMSE    : 0.260 mm" in text and "PASSED" in text


def test_system_check_report(records):
    text = system_check_report(records.store.system_check(records.system_check))
    assert "System check" in text and "C2" in text and "limit   : 1.000 mm" in text
    assert "Recalibrate" not in text


def test_transformation_report_shows_each_determination(records):
    store = records.store
    run = store.positioning(records.positioning)
    text = transformation_report(run, store.plan(run.plan_id))
    assert "patient  : patient-7" in text and "fraction : not recorded" in text
    assert "Determination 1" in text and "Determination 2" in text
    assert "tumour from isocentre  : 12.000 mm (tolerance 0.5 mm)" in text
    assert "chair move tX, tY, tZ  : -12.00, +0.00, +0.00 mm" in text
    # tX along the IEC longitudinal axis; α is the support rotation, β the roll
    assert "IEC lat, lng, vrt      : +0.00, -12.00, +0.00 mm" in text
    # β then α about fixed axes is not pitch-free in the IEC order: ψ = asin(sin β·sin α)
    assert "IEC pitch, roll, rot   : -0.013, -0.500, +1.500 deg" in text
    assert "(IEC 61217, beam line at gantry 90)" in text
    assert "mean discrepancy vector" in text
    assert "collimator angle lambda : -1.70 deg" in text
    assert "outcome" in text and "aligned" in text


def test_monitoring_report_has_events_and_permit(records):
    store = records.store
    mid = records.monitoring
    text = monitoring_report(
        store.monitoring(mid), store.frames(mid), store.permit_changes(monitoring_id=mid)
    )
    assert "end                         : movement" in text
    assert "beam off at frame           : 40" in text
    assert "target_moved" in text and "permit_on" in text
    assert "requested: report test" in text
    assert "frames with the beam on     : 40" in text
