import pytest

from spg.errors import StageRefused
from spg.workflow.session import Session, Stage

CAMS = ("cam1", "cam2", "cam3")


def calibrated(first_id: int = 10) -> Session:
    s = Session(CAMS)
    for k, cam in enumerate(CAMS):
        s = s.calibrated(cam, first_id + k)
    return s


def ready_for_beam() -> Session:
    s = calibrated()
    s = s.calibration_checked(s.current, passed=True)
    s = s.system_checked(s.current, passed=True)
    return s.positioned("P1", within_tolerance=True)


def test_calibration_always_allowed():
    Session(CAMS).require(Stage.CALIBRATION)


@pytest.mark.parametrize(
    "stage", [Stage.CALIBRATION_CHECK, Stage.SYSTEM_CHECK, Stage.POSITIONING, Stage.MONITORING]
)
def test_uncalibrated_camera_named(stage):
    s = Session(CAMS).calibrated("cam1", 1)
    with pytest.raises(StageRefused, match=r"accepted calibration of camera\(s\) cam2, cam3"):
        s.require(stage)


def test_system_check_needs_calibration_check():
    with pytest.raises(StageRefused, match="system check needs a passed calibration check"):
        calibrated().require(Stage.SYSTEM_CHECK)


def test_positioning_needs_system_check_naming_calibrations():
    s = calibrated(12)
    s = s.calibration_checked(s.current, passed=True)
    with pytest.raises(
        StageRefused, match="positioning needs a passed system check for calibrations 12, 13, 14"
    ):
        s.require(Stage.POSITIONING)


def test_failed_calibration_check_blocks_system_check():
    s = calibrated()
    s = s.calibration_checked(s.current, passed=False)
    with pytest.raises(StageRefused, match="calibration check"):
        s.require(Stage.SYSTEM_CHECK)


def test_failed_system_check_requires_recalibration():
    s = calibrated()
    s = s.calibration_checked(s.current, passed=True)
    s = s.system_checked(s.current, passed=False)
    with pytest.raises(StageRefused, match="recalibration"):
        s.require(Stage.POSITIONING)
    s = s.calibrated("cam2", 99)
    s.require(Stage.CALIBRATION_CHECK)


def test_monitoring_needs_positioning_within_tolerance():
    s = calibrated()
    s = s.calibration_checked(s.current, passed=True)
    s = s.system_checked(s.current, passed=True)
    s = s.positioned("P1", within_tolerance=False)
    with pytest.raises(StageRefused, match="monitoring needs a positioning within tolerance"):
        s.require(Stage.MONITORING)


def test_monitoring_allowed_after_positioning_then_hold_refuses():
    s = ready_for_beam()
    s.require(Stage.MONITORING, plan_id="P1")
    with pytest.raises(StageRefused, match="plan P2"):
        s.require(Stage.MONITORING, plan_id="P2")
    with pytest.raises(StageRefused, match="monitoring needs"):
        s.held().require(Stage.MONITORING)


def test_new_calibration_invalidates_checks():
    s = ready_for_beam().calibrated("cam1", 77)
    with pytest.raises(StageRefused, match="calibration check for calibrations 11, 12, 77"):
        s.require(Stage.SYSTEM_CHECK)


def test_check_on_stale_calibrations_refused():
    s = calibrated()
    with pytest.raises(StageRefused, match="but calibrations 10, 11, 12 are current"):
        s.calibration_checked({1, 2, 3}, passed=True)


def test_unknown_camera_refused():
    with pytest.raises(StageRefused, match="not part of this session"):
        Session(CAMS).calibrated("cam9", 1)
    with pytest.raises(StageRefused):
        Session(())
