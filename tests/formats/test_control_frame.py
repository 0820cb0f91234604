"""The control-frame file: the point format, ids 1-40, the packaged frame by default."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.control_frame import read_control_frame
from spg.room.control_frame import nominal_mount, thesis_control_frame


def test_unknown_target_id_is_rejected(tmp_path):
    path = tmp_path / "frame.txt"
    path.write_text("1 0 0 0\n2 1 0 0\n41 0 1 0\n")
    with pytest.raises(InputError, match="no known face"):
        read_control_frame(path)


def test_bad_number_names_the_file_and_line(tmp_path):
    path = tmp_path / "frame.txt"
    path.write_text("1 0 0 0\n2 1 x 0\n")
    with pytest.raises(InputError, match=r"frame.txt.*line 2"):
        read_control_frame(path)


def test_a_copy_of_the_packaged_file_reads_as_the_thesis_frame(tmp_path):
    path = tmp_path / "frame.txt"
    path.write_text((resources.files("spg.data") / "control_frame_40.txt").read_text())
    read = read_control_frame(path)
    packaged = thesis_control_frame()
    assert read.ids == packaged.ids == read_control_frame().ids
    np.testing.assert_array_equal(read.targets.points, packaged.targets.points)
    np.testing.assert_array_equal(read.targets.normals, packaged.targets.normals)
    assert read.beam_from_frame.matrix.tolist() == packaged.beam_from_frame.matrix.tolist()


def test_placement_and_diameter_are_passed_on(tmp_path):
    path = tmp_path / "frame.txt"
    path.write_text("1 0 0 0\n2 100 0 0\n11 0 100 0\n")
    mount = nominal_mount(np.zeros((1, 3)), 30.0)
    frame = read_control_frame(path, beam_from_frame=mount, diameter_mm=5.0)
    assert frame.beam_from_frame is mount
    assert np.all(frame.targets.diameters_mm == 5.0)
