"""BAL files: reading, writing (round trip) and bad input naming the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.formats.bal import format_bal, parse_bal, read_bal, write_bal
from spg.geometry.bundle.bal import BALProblem

BAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "external" / "bal"
SMALL = """2 3 4
0 0 -1.5 2.25
1 0 3e2 -4
0 1 5 6
1 2 7 8
0.1
0.2
0.3
1
2
-10
500
0.01
-0.001
0
0
0
0
0
-12
600
0
0
1
2
3
4
5
6
7
8
9
"""


def test_a_small_file_is_read():
    p = parse_bal(SMALL, "small.txt")
    assert (p.n_cameras, p.n_points, len(p.camera_index)) == (2, 3, 4)
    np.testing.assert_array_equal(p.camera_index, [0, 1, 0, 1])
    np.testing.assert_array_equal(p.point_index, [0, 0, 1, 2])
    np.testing.assert_array_equal(p.observations[1], [300.0, -4.0])
    np.testing.assert_array_equal(p.cameras[0], [0.1, 0.2, 0.3, 1, 2, -10, 500, 0.01, -0.001])
    np.testing.assert_array_equal(p.points[2], [7, 8, 9])


def test_parameters_may_share_lines():
    head, params = SMALL.split("0.1\n", 1)
    text = head + " ".join(("0.1\n" + params).split()) + "\n"
    assert np.array_equal(parse_bal(text, "x").cameras, parse_bal(SMALL, "x").cameras)


_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def _problems(draw):
    n_cam = draw(st.integers(1, 4))
    n_pt = draw(st.integers(1, 5))
    # every camera and every point observed at least once
    cams = list(range(n_cam)) + draw(st.lists(st.integers(0, n_cam - 1), max_size=6))
    pts = draw(st.permutations(list(range(n_pt)) + draw(
        st.lists(st.integers(0, n_pt - 1), min_size=max(0, len(cams) - n_pt),
                 max_size=max(0, len(cams) - n_pt)))))  # fmt: skip
    n = max(len(cams), len(pts))
    cams = (cams * n)[:n]
    pts = list(pts)[:n]
    if len(set(pts)) < n_pt:  # a point dropped by the cut: observe it by camera 0
        missing = sorted(set(range(n_pt)) - set(pts))
        cams += [0] * len(missing)
        pts += missing
    arr = lambda k: np.array(draw(st.lists(_finite, min_size=k, max_size=k)))  # noqa: E731
    return BALProblem(
        np.array(cams), np.array(pts), arr(2 * len(cams)).reshape(-1, 2),
        arr(9 * n_cam).reshape(n_cam, 9), arr(3 * n_pt).reshape(n_pt, 3),
    )  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(_problems())
def test_write_then_read_gives_the_same_problem(problem):
    back = parse_bal(format_bal(problem), "round-trip")
    for name in ("camera_index", "point_index", "observations", "cameras", "points"):
        np.testing.assert_array_equal(getattr(back, name), getattr(problem, name))


def test_write_bal_and_read_bal_files(tmp_path):
    p = parse_bal(SMALL, "small")
    write_bal(tmp_path / "out.txt", p)
    back = read_bal(tmp_path / "out.txt")
    np.testing.assert_array_equal(back.cameras, p.cameras)
    with pytest.raises(InputError, match="cannot write"):
        write_bal(tmp_path / "missing" / "out.txt", p)


def _edit(line: int, new: str | None) -> str:
    lines = SMALL.splitlines()
    if new is None:
        del lines[line - 1]
    else:
        lines[line - 1] = new
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("", 1, "empty"),
        (_edit(1, "2 3"), 1, "header"),
        (_edit(1, "2 x 4"), 1, "number of points .* not a whole number"),
        (_edit(1, "0 3 4"), 1, "number of cameras 0 is outside"),
        (_edit(1, "2 3 400"), 33, "ends after"),
        (_edit(3, "1 0 3e2"), 3, "found 3 field"),
        (_edit(3, "2 0 3e2 -4"), 3, "camera index 2 is outside 0 … 1"),
        (_edit(4, "0 -1 5 6"), 4, "point index -1 is outside"),
        (_edit(4, "0 1.5 5 6"), 4, "point index is not a whole number"),
        (_edit(5, "1 2 7 nan"), 5, "field 4 .* not finite"),
        (_edit(5, "1 2 7 eight"), 5, "field 4 .* not a number"),
        (_edit(8, "zero"), 8, "'zero' is not a number"),
        (_edit(9, "1e400"), 9, "not finite"),
        (_edit(31, None), 32, "expected 27 parameters .* found 26"),
        (SMALL + "10\n", 33, "unexpected content after the 27 parameters"),
    ],
)
def test_bad_input_names_the_line(text, line, match):
    with pytest.raises(InputError, match=match) as info:
        parse_bal(text, "bad.txt")
    assert info.value.source == "bad.txt"
    assert info.value.line == line
    assert f"bad.txt, line {line}" in str(info.value)


def test_an_unobserved_point_is_refused():
    text = _edit(5, "1 1 7 8")  # point 2 no longer observed
    with pytest.raises(InputError, match=r"point 2 .* no observation"):
        parse_bal(text, "bad.txt")


def test_the_bounded_reader_refuses_a_directory_and_a_missing_file(tmp_path):
    with pytest.raises(InputError, match="directory"):
        read_bal(tmp_path)
    with pytest.raises(InputError, match="no such file"):
        read_bal(tmp_path / "nope.txt")


@pytest.mark.skipif(not BAL.is_dir(), reason="../shared BAL data not available")
def test_problem_49_7776_reads_with_its_published_start_cost():
    from spg.geometry.bundle.bal_adjust import bal_cost

    p = read_bal(BAL / "problem-49-7776-pre.txt")
    assert (p.n_cameras, p.n_points, len(p.camera_index)) == (49, 7776, 31843)
    assert bal_cost(p) == pytest.approx(850912.46, abs=0.01)  # the README's figure
