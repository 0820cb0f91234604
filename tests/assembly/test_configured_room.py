"""Real and simulated cameras in one room: room.toml's files, a scene that follows the chair."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from spg.assembly.rooms import ConfiguredRoom
from spg.config import load_config
from spg.errors import StageRefused
from spg.geometry.dlt import DLTCamera
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.sim.chair import ChairModel
from spg.sim.chair_pty import PtyChairServer
from spg.store import RecordStore
from spg.workflow.context import SceneKind

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "room-real"

ROOM = f"""
[room]
name = "mixed cameras"
[survey]
chair = "{EXAMPLES / "chair-zero.txt"}"
[chair]
kind = "serial"
port = "{{chair}}"
[[cameras]]
name = "cam1"
station = 1
channel = 0
kind = "files"
paths = ["frames/*.png"]
lens = "{EXAMPLES / "cam1-lens.json"}"
[cameras.sensor]
pixel_mm = [0.0117, 0.0088]
resolution_px = [512, 512]
principal_point_px = [255.5, 255.5]
[[cameras]]
name = "cam2"
station = 2
channel = 1
model = "thesis"
"""


def test_files_simulation_and_the_chair_together(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    for k in range(2):
        cv2.imwrite(str(tmp_path / "frames" / f"{k}.png"), np.zeros((512, 512), np.uint8))
    model = ChairModel(start=ChairAxes(x_mm=12.0, rotation_deg=5.0))
    with PtyChairServer(model) as server:
        path = tmp_path / "room.toml"
        path.write_text(ROOM.format(chair=server.path), encoding="utf-8")
        room = ConfiguredRoom(load_config(path))
        try:
            with RecordStore.open(tmp_path / "r.sqlite") as store:
                ctx = room.context(store, tmp_path / "cal", operator="A. Physicist")
                cam1 = ctx.slot(name="cam1")
                assert (cam1.pixel.sh, cam1.pixel.width, cam1.pixel.cx) == (0.0117, 512, 255.5)
                assert isinstance(ctx.nominal[1], DLTCamera)  # the lens file, not the model
                assert ctx.nominal[1].pixel == cam1.pixel
                with pytest.raises(StageRefused, match=r"survey\.control is not configured"):
                    _ = ctx.survey.control
                assert ctx.survey.chair_zero.ids[0] == "C1"
                ctx.setup.prepare(SceneKind.SYSTEM_CHECK)
                ctx.grab()
                simulator = room._simulator
                assert simulator is not None and not simulator.contents.control_frame
                grabbed = simulator.last
                assert grabbed is not None
                expected = beam_from_patient(model.axes, ChairGeometry())
                np.testing.assert_allclose(grabbed.beam_from_patient.matrix, expected)
        finally:
            room.close()
