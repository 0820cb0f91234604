"""The calibration check: intersected minus surveyed coordinates (§9.1, Fig. 9.4), the one
convention of every SPG check, report and record."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spg.errors import InputError, ShapeError
from spg.geometry.control_check import check_against_control


def test_control_check_is_computed_minus_surveyed() -> None:
    computed = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    surveyed = np.array([[0.3, -0.4, 0.0], [1.0, 1.0, 2.0]])
    check = check_against_control(computed, surveyed)
    np.testing.assert_allclose(check.discrepancies, computed - surveyed)
    np.testing.assert_allclose(check.vector, [0.5, 1.0])
    np.testing.assert_allclose(check.rmse, np.sqrt([0.09 / 2, 0.16 / 2, 1.0 / 2]))
    assert check.rmse_vector == pytest.approx(math.sqrt((0.25 + 1.0) / 2))
    # Fig. 9.4: the vector RMSE is the root sum of squares of the axis RMSEs.
    assert check.rmse_vector == pytest.approx(float(np.linalg.norm(check.rmse)))
    with pytest.raises(InputError):
        check_against_control(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ShapeError):
        check_against_control(np.zeros((2, 3)), np.zeros((3, 3)))
