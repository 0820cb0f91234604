import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement


def test_still_is_identity():
    T = PatientMotionModel.still().at(12.3)
    np.testing.assert_allclose(T.matrix, np.eye(4))
    assert T.name == "beam_from_beam"


def test_breathing_sway_is_periodic_and_small():
    m = PatientMotionModel.breathing(amplitude_mm=0.3, period_s=4.0)
    p = np.array([[10.0, 20.0, 30.0]])
    a = m.at(1.0).apply(p)
    b = m.at(5.0).apply(p)
    np.testing.assert_allclose(a, b, atol=1e-9)
    d = a - p
    assert d[0, 1] == pytest.approx(0.3)  # peak at a quarter period, vertical
    assert np.linalg.norm(d) < 0.4
    np.testing.assert_allclose(m.at(0.0).apply(p), p, atol=1e-12)


def test_drift_grows_linearly():
    m = PatientMotionModel(drift_mm_per_s=np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(m.at(10.0).translation, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(m.at(-5.0).matrix, np.eye(4))  # before the start: nothing


def test_sudden_movement_ramps_and_holds():
    move = SuddenMovement(at_s=2.0, translation_mm=np.array([0.0, 0.0, 3.0]), duration_s=0.4)
    m = PatientMotionModel().with_sudden(move)
    assert m.at(1.99).translation[2] == 0.0
    assert m.at(2.2).translation[2] == pytest.approx(1.5)
    assert m.at(2.4).translation[2] == pytest.approx(3.0)
    assert m.at(9.0).translation[2] == pytest.approx(3.0)


def test_rotation_turns_about_the_pivot():
    move = SuddenMovement(at_s=0.0, rotation_deg=np.array([0.0, 10.0, 0.0]), duration_s=0.1)
    m = PatientMotionModel(sudden=(move,), pivot_mm=np.array([0.0, -100.0, 0.0]))
    T = m.at(1.0)
    np.testing.assert_allclose(T.apply([[0.0, -100.0, 0.0]]), [[0.0, -100.0, 0.0]], atol=1e-12)
    # the simulator's pivot is used only when the model has none
    free = PatientMotionModel(sudden=(move,))
    np.testing.assert_allclose(
        free.at(1.0, pivot_mm=[5.0, 5.0, 5.0]).apply([[5.0, 5.0, 5.0]]), [[5.0, 5.0, 5.0]]
    )


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 100.0))
def test_motion_is_rigid(t):
    m = PatientMotionModel(
        drift_deg_per_s=np.array([0.01, 0.02, 0.0]),
        sway_amplitude_mm=np.array([0.1, 0.3, 0.2]),
    ).with_sudden(SuddenMovement(3.0, np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0, 1.0])))
    R = m.at(t).rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        lambda: SuddenMovement(at_s=-1.0),
        lambda: SuddenMovement(at_s=1.0, duration_s=0.0),
        lambda: PatientMotionModel(sway_period_s=0.0),
        lambda: PatientMotionModel(drift_mm_per_s=np.array([1.0, 2.0])),
        lambda: PatientMotionModel().at(float("nan")),
    ],
)
def test_rejections(make):
    with pytest.raises(InputError):
        make()


@pytest.mark.parametrize("amplitude", [-0.1, float("nan"), float("inf")])
def test_breathing_rejects_a_negative_or_non_finite_amplitude(amplitude: float) -> None:
    with pytest.raises(InputError, match="sway_mm"):
        PatientMotionModel.breathing(amplitude)
