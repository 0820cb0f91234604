"""``spg transform`` end to end: JSON keys, --fixed-scale, --apply, suspects and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.geometry.rotation import matrix_from_axis_angle

KEYS = {
    "scale",
    "scale_std",
    "rotation",
    "rodrigues",
    "rodrigues_std",
    "translation",
    "sigma0",
    "dof",
    "iterations",
    "residuals",
    "mean_discrepancy",
    "suspects",
    "transformed",
}
R = matrix_from_axis_angle(np.array([0.3, -0.9, 2.2]))
T = np.array([300.0, -20.0, 1500.0])
S = 1.002


def _write(path: Path, ids: list[str], values: np.ndarray) -> Path:
    path.write_text(
        "# id X Y Z\n"
        + "".join(
            f"{i}, {v[0]:.6f}, {v[1]:.6f}, {v[2]:.6f}\n" for i, v in zip(ids, values, strict=True)
        )
    )
    return path


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    rng = np.random.default_rng(0)
    ids = [f"R{k}" for k in range(8)]
    scan = rng.uniform(-90.0, 90.0, (8, 3))
    beam = T + S * scan @ R.T + rng.normal(0.0, 0.2, scan.shape)
    plan = np.array([[0.0, 0.0, 0.0], [40.0, 30.0, 80.0]])
    return {
        "old": _write(tmp_path / "scan.txt", ids, scan),
        "new": _write(tmp_path / "beam.txt", ids, beam),
        "apply": _write(tmp_path / "plan.txt", ["tumour", "entry"], plan),
        "swapped": _write(
            tmp_path / "swapped.txt", [ids[k] for k in (0, 1, 5, 3, 4, 2, 6, 7)], beam
        ),
        "dir": tmp_path,
    }


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _base(files: dict[str, Path], new: str = "new") -> list[str]:
    return ["transform", "--from", str(files["old"]), "--to", str(files[new])]


def test_json_keys_and_values(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, [*_base(files), "--apply", str(files["apply"]), "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert set(data) == KEYS
    assert data["scale"] == pytest.approx(S, abs=5 * data["scale_std"])
    np.testing.assert_allclose(data["rotation"], R, atol=0.01)
    assert len(data["rodrigues"]) == len(data["rodrigues_std"]) == 3
    np.testing.assert_allclose(data["translation"], T, atol=3.0)
    assert data["dof"] == 17
    assert data["iterations"] >= 1
    assert 0.1 < data["sigma0"] < 0.3
    assert [r["id"] for r in data["residuals"]] == [f"R{k}" for k in range(8)]
    assert set(data["residuals"][0]) == {"id", "vx", "vy", "vz"}
    v = np.array([[r["vx"], r["vy"], r["vz"]] for r in data["residuals"]])
    assert data["mean_discrepancy"] == pytest.approx(np.linalg.norm(v, axis=1).mean())
    assert data["suspects"] == []
    tumour, entry = data["transformed"]
    assert set(tumour) == {"id", "X", "Y", "Z", "sX", "sY", "sZ"}
    assert tumour["id"] == "tumour" and entry["id"] == "entry"
    np.testing.assert_allclose([tumour["X"], tumour["Y"], tumour["Z"]], T, atol=1.0)
    assert 0 < tumour["sX"] < 1.0


def test_without_apply_nothing_is_transformed(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, [*_base(files), "--json"])
    assert code == 0
    assert json.loads(out)["transformed"] == []


def test_fixed_scale(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, [*_base(files), "--fixed-scale", "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["scale"] == 1.0 and data["scale_std"] == 0.0
    assert data["dof"] == 18


def test_swapped_targets_are_named(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, [*_base(files, "swapped"), "--sigma", "0.2", "--json"])
    assert code == 0
    data = json.loads(out)
    assert {s["id"] for s in data["suspects"][:2]} == {"R2", "R5"}
    assert set(data["suspects"][0]) == {"id", "w", "axis"}
    assert data["sigma0"] > 5.0


def test_readable_report(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys, [*_base(files, "swapped"), "--sigma", "0.2", "--apply", str(files["apply"])]
    )
    assert code == 0
    fragments = ("Transformation parameters", "rotation matrix", "Residuals", "sigma0")
    fragments += ("mean discrepancy", "suspect: point", "Transformed points", "tumour")
    for fragment in fragments:
        assert fragment in out, fragment


# --- bad input ----------------------------------------------------------------------------------


def _assert_error(code: int, err: str, *fragments: str) -> None:
    assert code != 0
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, err


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("R0 1 2 3\nR0 1 2 3\n", "line 2: duplicate id 'R0'"),
        ("R0 1 2 3\nR1 1 two 3\n", "line 2: field 3 ('two') is not a number"),
        ("R0 1 2 inf\n", "line 1: field 4 ('inf') is not finite"),
        ("R0 1 2\n", "line 1: expected an id and 3 numbers"),
        ("\n# empty\n", "no points"),
    ],
)
def test_bad_point_files(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str], text: str, fragment: str
) -> None:
    bad = files["dir"] / "bad.txt"
    bad.write_text(text)
    for argv in (
        ["transform", "--from", str(bad), "--to", str(files["new"])],
        ["transform", "--from", str(files["old"]), "--to", str(bad)],
        [*_base(files), "--apply", str(bad)],
    ):
        _assert_error(*_run(capsys, argv)[::2], "bad.txt", fragment)


def test_id_without_partner(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    new = files["dir"] / "extra.txt"
    new.write_text(files["new"].read_text() + "R99 1 2 3\n")
    code, _, err = _run(capsys, ["transform", "--from", str(files["old"]), "--to", str(new)])
    _assert_error(code, err, "extra.txt, line 10", "'R99' has no partner in", "scan.txt")


def test_too_few_and_collinear_points(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    two = _write(files["dir"] / "two.txt", ["a", "b"], np.array([[0.0, 0, 0], [1, 1, 1]]))
    _assert_error(
        *_run(capsys, ["transform", "--from", str(two), "--to", str(two)])[::2], "at least 3"
    )
    line = _write(files["dir"] / "line.txt", list("abcd"), np.outer(np.arange(4.0), [1, 2, 3]))
    _assert_error(
        *_run(capsys, ["transform", "--from", str(line), "--to", str(line)])[::2], "collinear"
    )


def test_missing_file(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(
        capsys, ["transform", "--from", str(files["dir"] / "no.txt"), "--to", str(files["new"])]
    )
    _assert_error(code, err, "no.txt", "no such file")


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_bad_sigma(files: dict[str, Path], capsys: pytest.CaptureFixture[str], value: str) -> None:
    _assert_error(*_run(capsys, [*_base(files), "--sigma", value])[::2], "--sigma")


def test_missing_option_is_a_usage_error(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _assert_error(*_run(capsys, ["transform", "--from", str(files["old"])])[::2], "--to")
