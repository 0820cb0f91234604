"""The stations' parameter files: one calibration file per station, read back as written."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.stations import read_station_calibration, save_station_calibration, station_file

from .test_calibration import _calibration


def test_station_file_names_the_station(tmp_path):
    assert station_file(tmp_path, 3) == tmp_path / "station-3.json"


def test_saved_station_calibration_reads_back(tmp_path):
    directory = tmp_path / "calibrations" / "room"
    assert read_station_calibration(directory, 2) is None
    calibration = _calibration()
    path = save_station_calibration(directory, 2, calibration)
    assert path == station_file(directory, 2) and path.is_file()
    read = read_station_calibration(directory, 2)
    assert read is not None
    assert calibration.camera is not None
    np.testing.assert_array_equal(read.camera.b, calibration.camera.b)
    assert read_station_calibration(directory, 1) is None


def test_unwritable_directory_is_a_named_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory", encoding="utf-8")
    with pytest.raises(InputError, match="cannot create the calibration directory"):
        save_station_calibration(blocker / "sub", 1, _calibration())


def test_bad_parameter_file_is_a_named_error(tmp_path):
    station_file(tmp_path, 4).write_text("{", encoding="utf-8")
    with pytest.raises(InputError):
        read_station_calibration(tmp_path, 4)
