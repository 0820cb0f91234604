"""The file work behind spg intersect / transform / survey: bad input is named before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from spg.errors import InputError
from spg.workflow.core_tasks import intersect_files, survey_files, transform_files


def test_every_camera_needs_its_observation_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"2 --camera option.*1 observation file"):
        intersect_files([tmp_path / "a.json", tmp_path / "b.json"], [tmp_path / "a.txt"])


def test_survey_off_axis_limit_is_checked_first(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"--max-off-axis.*\(0, 90\)"):
        survey_files(tmp_path / "none", tmp_path / "none", max_off_axis_deg=90.0)


def test_transform_carries_further_points_with_their_std(tmp_path: Path) -> None:
    old = tmp_path / "old.txt"
    new = tmp_path / "new.txt"
    extra = tmp_path / "extra.txt"
    old.write_text("1 0 0 0\n2 100 0 0\n3 0 100 0\n4 0 0 100\n")
    new.write_text("1 10 0 0\n2 110 0 0\n3 10 100 0\n4 10 0 100\n")
    extra.write_text("T 50 50 50\n")
    run = transform_files(old, new, fixed_scale=True, apply=extra)
    assert run.moved_ids == ("T",)
    assert run.moved is not None
    assert run.moved.points[0].tolist() == pytest.approx([60.0, 50.0, 50.0], abs=1e-9)
    with pytest.raises(InputError, match="--sigma"):
        transform_files(old, new, sigma=-1.0)
