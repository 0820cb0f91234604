"""Surveyed targets with σ: the spg survey --json result and point files of 3 or 6 columns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.surveyed import read_surveyed_points


def test_six_and_three_columns(tmp_path: Path) -> None:
    path = tmp_path / "s.txt"
    path.write_text("# id X Y Z sX sY sZ\nA 1 2 3 0.1 0.2 0.3\nB 4 5 6 0 0 0\n")
    s = read_surveyed_points(path)
    assert s.ids == ("A", "B")
    np.testing.assert_array_equal(s.xyz_mm, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(s.sigma_mm[0], [0.1, 0.2, 0.3])
    path.write_text("A 1 2 3\n")
    assert np.isnan(read_surveyed_points(path).sigma_mm).all()


def test_the_survey_json(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    targets = {"7": {"X": 1, "Y": 2, "Z": 3, "sX": 0.1, "sY": 0.1, "sZ": 0.2}}
    path.write_text(json.dumps({"converged": True, "targets": targets}))
    s = read_surveyed_points(path)
    assert s.ids == ("7",) and s.as_dict()["7"].tolist() == [1, 2, 3]
    assert s.sigma_mm[0, 2] == 0.2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("A 1 2 3 0.1 0.1\n", "line 1: expected an id and 3 numbers"),
        ("A 1 2 3 0.1 0.1 0.1\nB 1 2 3\n", "line 2: expected an id and 6 numbers"),
        ("A 1 2 3 0.1 -0.1 0.1\n", "line 1: a standard deviation"),
        ("A 1 2 3\nA 1 2 3\n", "duplicate id 'A'"),
        ("# nothing\n", "holds no points"),
        ('{"targets": {"1": {"X": 1, "Y": 2}}}', r"targets\.1\.Z: must be a number"),
        ('{"targets": {"1": {"X": 1, "Y": 2, "Z": 3, "sX": -1}}}', r"targets\.1\.sX"),
        ('{"sigma0": 1}', "expected the 'targets' of spg survey --json"),
    ],
)
def test_defects_name_the_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"bad\.txt.*{match}"):
        read_surveyed_points(path)
