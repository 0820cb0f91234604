"""``spg align`` end to end: JSON keys, signs proved on the output, report and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spg.cli import main
from spg.geometry.motion import PatientMotion

KEYS = {"translation", "alpha_deg", "beta_deg", "collimator_deg", "six_dof", "entry_after"}
TUMOUR = ["--tumour", "-10", "5", "-3"]
ENTRY = ["--entry", "20", "60", "-80"]
SECOND = ["--second-tumour-point", "-4", "15", "-3"]


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _motion(d: dict) -> PatientMotion:
    return PatientMotion(
        np.array(d["translation"]),
        np.radians(d["alpha_deg"]),
        np.radians(d["beta_deg"]),
        np.radians(d.get("gamma_deg", 0.0)),
    )


def test_json_keys_and_the_motion_they_describe(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, ["align", *TUMOUR, *ENTRY, *SECOND, "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert set(data) == KEYS
    assert data["translation"] == [10.0, -5.0, 3.0]
    d = float(np.linalg.norm(np.array([20, 60, -80]) - [-10, 5, -3]))
    np.testing.assert_allclose(data["entry_after"], [0.0, 0.0, d], atol=1e-9)
    # Applying the reported chair motion puts the tumour at the origin and the entry on +Z.
    chair = _motion(data)
    moved = chair.apply(np.array([[-10, 5, -3], [20, 60, -80], [-4, 15, -3]], dtype=float))
    np.testing.assert_allclose(moved[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(moved[1], data["entry_after"], atol=1e-9)
    lam = np.radians(data["collimator_deg"])
    mark = np.array([-np.sin(lam), np.cos(lam)])  # Rz(λ)·(0, 1, 0)
    axis = moved[2, :2] / np.linalg.norm(moved[2, :2])
    np.testing.assert_allclose(mark, axis, atol=1e-9)
    # The couch's three rotations end with the tumour axis vertical.
    assert set(data["six_dof"]) == {"translation", "alpha_deg", "beta_deg", "gamma_deg"}
    assert data["six_dof"]["gamma_deg"] == pytest.approx(-data["collimator_deg"])
    couch = _motion(data["six_dof"]).apply(np.array([[20, 60, -80], [-4, 15, -3]], dtype=float))
    np.testing.assert_allclose(couch[0], [0.0, 0.0, d], atol=1e-9)
    assert abs(couch[1, 0]) < 1e-9 and couch[1, 1] > 0


def test_without_second_point(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, ["align", *TUMOUR, *ENTRY, "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["collimator_deg"] is None
    assert data["six_dof"]["gamma_deg"] == 0.0


def test_readable_report(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, ["align", *TUMOUR, *ENTRY, *SECOND])
    assert code == 0
    for fragment in ("alpha about +Y", "beta about +X", "gamma about +Z", "collimator angle"):
        assert fragment in out
    code, out, _ = _run(capsys, ["align", *TUMOUR, *ENTRY])
    assert "no second tumour point" in out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["align", *TUMOUR, "--entry", "-10", "5", "-3"], "entry point coincides"),
        (["align", *TUMOUR, *ENTRY, "--second-tumour-point", "-10", "5", "-3"], "no tumour axis"),
        (["align", *TUMOUR, "--entry", "-10", "5", "50", "--second-tumour-point", "-10", "5", "9"],
         "along the beam"),
        (["align", "--tumour", "a", "b", "c", *ENTRY], "--tumour"),
        (["align", "--tumour", "1", "2", *ENTRY], "Usage: spg align"),
        (["align", *TUMOUR], "--entry"),
        (["align", "--tumour", "nan", "0", "0", *ENTRY], "non-finite"),
    ],
)  # fmt: skip
def test_bad_input(capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str) -> None:
    code, _, err = _run(capsys, argv)
    assert code != 0
    assert "Traceback" not in err
    assert fragment in err, err
