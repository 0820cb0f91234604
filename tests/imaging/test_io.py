"""Reading and writing 8-bit grey images: round trips and every rejection path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from spg.errors import InputError, ShapeError
from spg.imaging.io import read_grey, write_grey, write_rgb


def test_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    path = tmp_path / "a.png"
    write_grey(path, image)
    back = read_grey(path)
    assert back.dtype == np.uint8 and back.shape == (37, 53)
    np.testing.assert_array_equal(back, image)


def test_rgb_overlay_is_written(tmp_path: Path) -> None:
    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    rgb[1, 2] = (10, 200, 30)
    write_rgb(tmp_path / "o.png", rgb)
    with Image.open(tmp_path / "o.png") as img:
        assert img.mode == "RGB"
        assert img.getpixel((2, 1)) == (10, 200, 30)


@pytest.mark.parametrize(
    ("mode", "array", "message"),
    [
        ("RGB", np.zeros((4, 4, 3), np.uint8), "not a grey image"),
        ("I;16", np.zeros((4, 4), np.uint16), "wrong bit depth: a 16-bit"),
        ("1", np.zeros((4, 4), bool), "wrong bit depth: a 1-bit"),
        ("F", np.zeros((4, 4), np.float32), "wrong bit depth"),
    ],
)
def test_wrong_kind_of_image_is_named(
    tmp_path: Path, mode: str, array: np.ndarray, message: str
) -> None:
    path = tmp_path / ("x.tiff" if mode == "F" else "x.png")
    Image.fromarray(array).convert(mode).save(path)
    with pytest.raises(InputError, match=message) as info:
        read_grey(path)
    assert str(path) in str(info.value)


def test_missing_directory_and_non_image_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_grey(tmp_path / "absent.png")
    with pytest.raises(InputError, match="is a directory"):
        read_grey(tmp_path)
    text = tmp_path / "notes.png"
    text.write_text("not a picture")
    with pytest.raises(InputError, match="not an image file") as info:
        read_grey(text)
    assert "notes.png" in str(info.value)


def test_truncated_png_is_an_input_error(tmp_path: Path) -> None:
    good = tmp_path / "g.png"
    write_grey(good, np.full((64, 64), 7, np.uint8))
    data = good.read_bytes()
    bad = tmp_path / "t.png"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"t\.png"):
        read_grey(bad)


def test_writing_bad_arrays_and_paths() -> None:
    with pytest.raises(InputError, match="8-bit"):
        write_grey("/nonexistent/x.png", np.zeros((3, 3), np.uint16))
    with pytest.raises(ShapeError):
        write_grey("x.png", np.zeros((3, 3, 3), np.uint8))
    with pytest.raises(InputError, match="empty"):
        write_grey("x.png", np.zeros((0, 3), np.uint8))
    with pytest.raises(ShapeError):
        write_rgb("x.png", np.zeros((3, 3), np.uint8))
    with pytest.raises(InputError, match="cannot write"):
        write_grey("/nonexistent-dir/x.png", np.zeros((3, 3), np.uint8))
