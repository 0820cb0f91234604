"""Point files: ``id X Y Z`` / ``id column row``; every defect names the file and the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.points import (
    PointTable,
    format_points,
    match_ids,
    parse_points,
    read_points,
    write_points,
)


def test_whitespace_commas_comments_and_string_ids() -> None:
    text = (
        "# control targets, mm\n"
        "\n"
        "01  1.5 2.5 3.5\n"
        "A2,4,5,6   # trailing comment\n"
        "  t3 \t -7e2 , 0.0 1e-3\n"
    )
    table = parse_points(text, 3, source="frame.txt")
    assert table.ids == ("01", "A2", "t3")  # ids stay strings: "01" is not 1
    np.testing.assert_array_equal(
        table.values, [[1.5, 2.5, 3.5], [4.0, 5.0, 6.0], [-700.0, 0.0, 1e-3]]
    )
    assert table.lines == (3, 4, 5)
    assert table.source == "frame.txt"
    assert len(table) == 3
    assert table.values.dtype == np.float64


def test_two_column_files() -> None:
    table = parse_points("1 100.25 200.5\n2 0 511\n", 2)
    assert table.values.shape == (2, 2)
    np.testing.assert_array_equal(table.as_dict()["2"], [0.0, 511.0])


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("1 1 2 3\n1 4 5 6\n", 2, "duplicate id '1' (first on line 1)"),
        ("1 1 2 3\n2 4 x 6\n", 2, "field 3 ('x') is not a number"),
        ("1 nan 2 3\n", 1, "not finite"),
        ("1 1 inf 3\n", 1, "not finite"),
        ("1 1 2 -Infinity\n", 1, "not finite"),
        ("# header\n1 1 2\n", 2, "expected an id and 3 numbers, found 3 field(s)"),
        ("1 1 2 3 4\n", 1, "found 5 field(s)"),
        ("1 1 2 3\n2\n", 2, "found 1 field(s)"),
    ],
)
def test_bad_lines_name_file_and_line(text: str, line: int, fragment: str) -> None:
    with pytest.raises(InputError) as info:
        parse_points(text, 3, source="pts.txt")
    assert info.value.source == "pts.txt"
    assert info.value.line == line
    assert fragment in str(info.value)
    assert str(info.value).startswith(f"pts.txt, line {line}: ")


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n   # another\n"])
def test_empty_file_rejected(text: str) -> None:
    with pytest.raises(InputError, match="no points") as info:
        parse_points(text, 2, source="empty.txt")
    assert info.value.source == "empty.txt"


def test_read_points_from_disk(tmp_path: Path) -> None:
    path = tmp_path / "obs.txt"
    path.write_text("7 10 20\n8 30 40\n", encoding="utf-8")
    table = read_points(path, 2)
    assert table.ids == ("7", "8")
    assert table.source == str(path)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.txt"
    with pytest.raises(InputError, match="no such file") as info:
        read_points(path, 3)
    assert info.value.source == str(path)


def test_unreadable_file(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.txt"
    bad.write_bytes(b"1 2 3 4 # caf\xe9\n")
    with pytest.raises(InputError, match="cannot read"):
        read_points(bad, 3)
    with pytest.raises(InputError, match="cannot read"):
        read_points(tmp_path, 3)  # a directory


def test_error_in_file_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "ctl.txt"
    path.write_text("1 1 2 3\n2 1 2\n", encoding="utf-8")
    with pytest.raises(InputError) as info:
        read_points(path, 3)
    assert str(info.value).startswith(f"{path}, line 2: ")


def test_match_ids_pairs_and_reorders() -> None:
    control = parse_points("1 0 0 0\n2 1 1 1\n3 2 2 2\n", 3, source="ctl")
    obs = parse_points("3 5 6\n1 7 8\n", 2, source="obs")
    c, o = match_ids(control, obs)
    assert c.ids == o.ids == ("3", "1")
    np.testing.assert_array_equal(c.values, [[2, 2, 2], [0, 0, 0]])
    assert c.lines == (3, 1)


def test_match_ids_rejects_an_orphan() -> None:
    control = parse_points("1 0 0 0\n2 1 1 1\n", 3, source="ctl")
    obs = parse_points("1 5 6\n9 7 8\n", 2, source="obs")
    with pytest.raises(InputError) as info:
        match_ids(control, obs)
    assert info.value.source == "obs"
    assert info.value.line == 2
    assert "'9' has no partner in ctl" in str(info.value)


def test_subset_missing_id() -> None:
    table = parse_points("1 0 0 0\n", 3, source="ctl")
    with pytest.raises(InputError, match="no point with id 5"):
        table.subset(["1", "5"])


def test_write_read_round_trip(tmp_path: Path) -> None:
    points = {"a": np.array([1.23456, -2.0, 3.5]), "b": np.array([0.0, 1e3, -1e-4])}
    path = tmp_path / "out.txt"
    write_points(path, points)
    table = read_points(path, 3)
    assert table.ids == ("a", "b")
    np.testing.assert_allclose(table.values, [[1.2346, -2.0, 3.5], [0.0, 1000.0, -0.0001]])
    assert format_points(table) == path.read_text(encoding="utf-8")


def test_format_digits() -> None:
    assert format_points({"1": np.array([1.0, 2.0])}, digits=1) == "1 1.0 2.0\n"


def test_point_table_is_frozen() -> None:
    table = PointTable(("1",), np.zeros((1, 3)), "x", (1,))
    with pytest.raises(AttributeError):
        table.source = "y"  # type: ignore[misc]


def test_point_json_writes_the_six_keys_with_the_given_number_format() -> None:
    from spg.formats.points import point_json

    out = point_json(np.array([1.0, 2.0, 3.0]), np.array([0.1, np.nan, 0.3]))
    assert list(out) == ["X", "Y", "Z", "sX", "sY", "sZ"]
    assert out["X"] == 1.0 and type(out["X"]) is float and np.isnan(out["sY"])
    nulls = point_json([1, 2, 3], [0.1, np.nan, 0.3], lambda v: None if np.isnan(v) else v)
    assert nulls["sY"] is None and nulls["sZ"] == 0.3
