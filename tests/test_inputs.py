"""Inputs that cannot hurt (issue 13): the shared reader's limits, one regression test per class
the fuzzer found, and a Hypothesis fuzz test per parser within a fixed budget.

The longer campaign is ``SPG_FUZZ_EXAMPLES=20000 uv run --frozen pytest tests/test_inputs.py -k
fuzz -p no:cacheprovider`` (docs/RELIABILITY.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spg import inputs
from spg.cli import main
from spg.config import load_config, parse_config
from spg.errors import InputError, SPGError
from spg.formats.bundle import parse_project, read_project
from spg.formats.calibration import parse_calibration, read_calibration
from spg.formats.plan import parse_plan, read_plan
from spg.formats.points import MAX_POINTS, parse_points, read_points
from spg.formats.survey import parse_observations
from spg.geometry.pixel import PixelGeometry
from spg.imaging.io import load_scene, read_grey
from spg.imaging.scene import parse_scene

NESTED = "[" * 1000 + "]" * 1000
BUDGET = int(os.environ.get("SPG_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=BUDGET, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------- the reader's limits


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_devices_are_refused_unread(device: str) -> None:
    with pytest.raises(InputError, match="not a regular file"):
        inputs.read_text(device)
    with pytest.raises(InputError, match="not a regular file"):
        read_points(device, 3)
    with pytest.raises(InputError, match="not a regular file"):
        read_grey(device)


def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        read_plan(fifo)


def test_a_file_over_the_size_limit_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "room.toml"
    with big.open("wb") as handle:
        handle.truncate(inputs.MAX_CONFIG_BYTES + 1)  # sparse: costs no disk
    with pytest.raises(InputError, match="more than the limit of 1,048,576 bytes"):
        load_config(big)


@pytest.mark.parametrize(
    "reader",
    [read_project, read_calibration, load_scene],
    ids=["bundle project", "calibration", "scene"],
)
def test_deeply_nested_json_is_an_input_error(tmp_path: Path, reader) -> None:
    path = tmp_path / "nested.json"
    path.write_text(NESTED)
    with pytest.raises(InputError, match="nested more deeply than the limit of 64"):
        reader(path)


def test_deeply_nested_toml_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "room.toml"
    path.write_text("x = " + NESTED)
    with pytest.raises(InputError, match="nested more deeply"):
        load_config(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"a": ' + "9" * 5000 + "}", "5000 digits is out of range"),
        ('{"a": 1e400}', "1e400 is out of range"),
        ('{"a": NaN}', "NaN is not a number SPG accepts"),
    ],
)
def test_numbers_json_cannot_hold(text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        inputs.parse_json(text, "x.json")


def test_a_5000_digit_integer_in_room_toml(tmp_path: Path) -> None:
    path = tmp_path / "room.toml"
    path.write_text("[room]\nname = 1" + "0" * 5000 + "\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(path)


def _png_header(width: int, height: int) -> bytes:
    """A PNG that claims ``width`` × ``height`` grey pixels (and holds almost none)."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0"))


@pytest.mark.parametrize("side", [20_000, 9_000])  # 400 Mpx (a PIL bomb) and 81 Mpx
def test_an_image_claiming_too_many_pixels_is_refused_before_decoding(
    tmp_path: Path, side: int
) -> None:
    path = tmp_path / "bomb.png"
    path.write_bytes(_png_header(side, side))
    with pytest.raises(InputError, match=r"pixels|decompression bomb"):
        read_grey(path)


def test_calibration_statistics_must_be_finite(tmp_path: Path) -> None:
    from spg.formats.calibration import FORMAT, VERSION

    body = {
        "format": FORMAT,
        "version": VERSION,
        "parameters": {
            f"b{r}{c}": 0.5 for r in (1, 2, 3) for c in (1, 2, 3, 4) if (r, c) != (3, 4)
        },
        "iterations": 4,
        "residuals": [{"id": "1", "vx": 0.001, "vy": float("nan")}],
    }
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(body))
    with pytest.raises(InputError) as bad:
        read_calibration(path)
    assert bad.value.field == "residuals[0].vy"
    body["residuals"] = []
    body["iterations"] = float("inf")
    path.write_text(json.dumps(body))
    with pytest.raises(InputError) as bad:
        read_calibration(path)
    assert bad.value.field == "iterations"
    body["iterations"] = 4
    body["parameters"]["b12"] = 1e300  # overflowed the adjustment as an --initial file
    path.write_text(json.dumps(body))
    with pytest.raises(InputError, match="out of range") as bad:
        read_calibration(path)
    assert bad.value.field == "parameters.b12"


def test_absurd_rasters_are_refused() -> None:
    with pytest.raises(InputError, match="at most 100000 pixels"):
        PixelGeometry(sh=0.01, sv=0.01, cx=1, cy=1, width=99999999999999999999, height=5)
    with pytest.raises(InputError, match="within ±100000"):
        PixelGeometry(sh=0.01, sv=0.01, cx=1e308, cy=256, width=512, height=512)


def test_pixel_origin_1e308_is_one_error_line(tmp_path: Path, capsys) -> None:
    control = tmp_path / "control.txt"
    control.write_text("".join(f"{i} {i} {i * i % 7} {i % 3} \n" for i in range(8)))
    observed = tmp_path / "observed.txt"
    observed.write_text("".join(f"{i} {10 * i} {5 * i}\n" for i in range(8)))
    code = main(
        [
            "calibrate",
            "--control",
            str(control),
            "--observations",
            str(observed),
            "--pixel-scale",
            "0.01",
            "0.01",
            "--pixel-origin",
            "1e308",
            "256",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.startswith("spg: error: --pixel-origin: must be finite and within ±100000")


def test_a_point_file_is_bounded(tmp_path: Path) -> None:
    text = "".join(f"P{i} 0 0 0\n" for i in range(MAX_POINTS + 1))
    with pytest.raises(InputError, match="more than 10,000 points") as bad:
        parse_points(text, 3, "many.txt")
    assert bad.value.line == MAX_POINTS + 1


def test_render_work_is_bounded() -> None:
    from spg.imaging.distractors import SunPatch
    from spg.imaging.render_types import Optics

    with pytest.raises(InputError, match="psf_sigma_px: must be at most 20"):
        Optics(psf_sigma_px=1000.0)
    with pytest.raises(InputError, match=r"softness: must be within 0\.\.100"):
        SunPatch([[0, 0], [10, 0], [0, 10]], 200, 1e9)


def test_a_one_pixel_checkerboard_is_refused_quickly() -> None:
    import time

    import numpy as np

    from spg.imaging.threshold import suggest_threshold

    board = ((np.indices((1024, 1024)).sum(axis=0) % 2) * 255).astype(np.uint8)
    start = time.process_time()
    with pytest.raises(InputError, match="no threshold gives a target"):
        suggest_threshold(board)
    assert time.process_time() - start < 5.0  # was 12 s for 1024² (50 s for 2048²)


# ------------------------------------------------------------------------- the fuzz tests

TEXT = st.text(
    alphabet=st.sampled_from(list("0123456789 .-+eE\n\t#,abcXYZ[]{}\"'=:nNaIiFf")), max_size=400
)
JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5)
    ),
    max_leaves=30,
)


def _only_input_errors(call) -> None:
    """The parser returns, or refuses with an SPG error: never another exception."""
    with contextlib.suppress(SPGError):
        call()


@FUZZ
@given(TEXT, st.sampled_from([2, 3]))
def test_fuzz_points(text: str, columns: int) -> None:
    _only_input_errors(lambda: parse_points(text, columns, "fuzz"))


@FUZZ
@given(TEXT)
def test_fuzz_plan(text: str) -> None:
    _only_input_errors(lambda: parse_plan(text, "fuzz"))


@FUZZ
@given(TEXT)
def test_fuzz_survey(text: str) -> None:
    _only_input_errors(lambda: parse_observations(text, "fuzz"))


@FUZZ
@given(TEXT)
def test_fuzz_json_reader(text: str) -> None:
    _only_input_errors(lambda: inputs.parse_json(text, "fuzz"))


@FUZZ
@given(TEXT)
def test_fuzz_toml_reader(text: str) -> None:
    _only_input_errors(lambda: inputs.parse_toml(text, "fuzz"))


@FUZZ
@given(JSONISH)
def test_fuzz_calibration(data: object) -> None:
    _only_input_errors(lambda: parse_calibration(data, "fuzz"))
    _only_input_errors(
        lambda: parse_calibration(
            {"format": "spg-calibration", "version": 1, "parameters": data}, "fuzz"
        )
    )


@FUZZ
@given(JSONISH)
def test_fuzz_bundle_project(data: object) -> None:
    _only_input_errors(lambda: parse_project(data, "fuzz"))


@FUZZ
@given(JSONISH)
def test_fuzz_scene(data: object) -> None:
    _only_input_errors(lambda: parse_scene(data, "fuzz"))


@FUZZ
@given(JSONISH)
def test_fuzz_room_config(data: object) -> None:
    tables = data if isinstance(data, dict) else {"room": data}
    _only_input_errors(lambda: parse_config(tables, source="fuzz", base=Path(".")))


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_image_reader(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = tmp_path_factory.mktemp("img") / "x.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + data if data[:1] == b"P" else data)
    _only_input_errors(lambda: read_grey(path))
