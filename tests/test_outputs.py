"""Every file SPG creates is readable by its owner only (issue 13: records hold patient
identifiers): the shared writer, each kind of file through its writer, and `--out` of the CLI."""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.outputs import PRIVATE_MODE, private_file, write_private_bytes, write_private_text

from .cli.test_detect import SCENE


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture(autouse=True)
def open_umask() -> Iterator[None]:
    """The widest umask: whatever SPG gets is what it asked for."""
    old = os.umask(0)
    try:
        yield
    finally:
        os.umask(old)


def test_a_new_file_is_owner_only(tmp_path: Path) -> None:
    write_private_text(tmp_path / "a.txt", "patient 1\n")
    write_private_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert mode(tmp_path / "a.txt") == mode(tmp_path / "b.bin") == PRIVATE_MODE == 0o600
    assert (tmp_path / "a.txt").read_text() == "patient 1\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"


def test_a_world_readable_file_is_replaced_by_an_owner_only_one(tmp_path: Path) -> None:
    target = tmp_path / "report.txt"
    target.write_text("old")
    target.chmod(0o644)
    write_private_text(target, "new")
    assert target.read_text() == "new" and mode(target) == 0o600


def test_a_failed_write_leaves_the_old_file_and_no_litter(tmp_path: Path) -> None:
    target = tmp_path / "plan.txt"
    write_private_text(target, "kept")
    with pytest.raises(RuntimeError), private_file(target) as handle:
        handle.write("half")
        raise RuntimeError("disk full")
    assert target.read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.txt"]


def test_a_missing_directory_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        write_private_text(tmp_path / "no" / "such.txt", "x")


def _plan(path: Path) -> list[Path]:
    from spg.formats.plan import write_plan
    from spg.room.head import make_plan
    from spg.room.model import standard_room

    write_plan(path / "plan.txt", make_plan(standard_room().head, np.random.default_rng(0)))
    return [path / "plan.txt"]


def _points(path: Path) -> list[Path]:
    from spg.formats.points import write_points

    write_points(path / "points.txt", {"1": np.array([1.0, 2.0, 3.0])})
    return [path / "points.txt"]


def _image(path: Path) -> list[Path]:
    from spg.imaging.io import write_grey, write_rgb

    write_grey(path / "grey.png", np.zeros((4, 5), dtype=np.uint8))
    write_rgb(path / "overlay.png", np.zeros((4, 5, 3), dtype=np.uint8))
    return [path / "grey.png", path / "overlay.png"]


def _plot(path: Path) -> list[Path]:
    from types import SimpleNamespace

    from spg.report.plots import monitoring_plot

    n = np.arange(5)
    trace = SimpleNamespace(
        timestamp_s=n * 0.04,
        frame=n,
        max_displacement_mm=n * 0.1,
        tumour_displacement_mm=n * 0.1,
        entry_displacement_mm=n * 0.1,
        permit_on=np.ones(5, dtype=bool),
    )
    return [monitoring_plot(trace, 2.0, path / "trace.png")]


def _recording(path: Path) -> list[Path]:
    from spg.devices.protocols import Frame
    from spg.devices.recording import write_recording

    image = np.zeros((4, 4), dtype=np.uint8)
    write_recording(path / "rec", [[Frame("cam1", 0, 0.0, image)]])
    return [path / "rec" / "frames.csv", path / "rec" / "cam1" / "000000.png"]


WRITERS: dict[str, Callable[[Path], list[Path]]] = {
    "plan": _plan,
    "points": _points,
    "images": _image,
    "plot": _plot,
    "recording": _recording,
}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_each_writer_creates_owner_only_files(name: str, tmp_path: Path) -> None:
    for path in WRITERS[name](tmp_path):
        assert mode(path) == 0o600, path


def test_render_out_and_truth_are_owner_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    out, truth = tmp_path / "frame.png", tmp_path / "truth.txt"
    assert main(["render", str(scene), "--out", str(out), "--truth", str(truth)]) == 0
    capsys.readouterr()
    assert mode(out) == mode(truth) == 0o600
