"""Simulated cameras with the chair and the relay on their real transports (issue 11).

``spg sim chair`` (a pty, driven by the serial chair driver) and ``spg sim interlock`` (Modbus
TCP) serve their simulators while the cameras are simulated: the stages run end to end, and the
simulated scene follows the position the chair reports at each grab — so ``spg monitor`` after
``spg position`` finds the patient in place and needs no move.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.formats.plan import write_plan
from spg.room.chair import ChairAxes
from spg.room.head import make_plan, standard_head
from spg.sim.chair import ChairModel
from spg.sim.chair_pty import PtyChairServer
from spg.sim.relay import ModbusRelaySimulator, RelayModule
from spg.store import RecordStore

ROOM = """
[room]
name = "mixed room"
[chair]
kind = "serial"
port = "{chair}"
move_timeout_s = 60
[interlock]
kind = "modbus"
host = "127.0.0.1"
port = {port}
coil = 1
unit = 2
heartbeat_timeout_ms = 5000
{cameras}
"""
CAMERA = """
[[cameras]]
name = "cam{i}"
station = {i}
channel = {c}
model = "{model}"
seed = {i}
"""


@pytest.fixture
def transports() -> Iterator[tuple[ChairModel, str, int]]:
    model = ChairModel(speed_mm_s=400.0, speed_deg_s=60.0)  # a quick chair: the test waits for it
    with (
        PtyChairServer(model) as chair,
        ModbusRelaySimulator(RelayModule(10.0), coil=1, unit=2) as relay,
    ):
        yield model, chair.path, relay.port


def _run(capsys, config: Path, db: Path, *args: str) -> tuple[int, str, str]:
    code = main([*args, "--config", str(config), "--db", str(db), "--operator", "A. Physicist"])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_stages_with_simulated_cameras_and_real_transports(transports, tmp_path, capsys) -> None:
    model, chair_path, port = transports
    models = {1: "thesis", 2: "thesis", 3: "thesis"}
    cameras = "".join(CAMERA.format(i=i, c=i - 1, model=models[i]) for i in (1, 2, 3))
    config = tmp_path / "room.toml"
    config.write_text(ROOM.format(chair=chair_path, port=port, cameras=cameras), encoding="utf-8")
    db = tmp_path / "records.sqlite"
    plan = tmp_path / "plan.txt"
    write_plan(plan, make_plan(standard_head(), np.random.default_rng(0), ct_noise_mm=0.1))

    code, out, err = _run(capsys, config, db, "calibrate-room", "--json", "--yes")
    assert code == 0, err  # the simulated cameras see the control frame
    assert [c["accepted"] for c in json.loads(out)["calibration"]] == [True] * 3

    code, out, err = _run(capsys, config, db, "system-check", "--yes")
    assert code == 0 and "System check passed" in out, err
    assert model.axes == ChairAxes()  # the system check drove the served chair to zero

    code, out, err = _run(capsys, config, db, "position", "--plan", str(plan), "--yes", "--json")
    assert code == 0, err
    its = json.loads(out)["positioning"]["iterations"]
    assert its[0]["move"] is not None and its[-1]["within_tolerance"]
    moved = model.axes
    assert moved != ChairAxes()  # the chair process moved, and the scene followed it

    code, out, err = _run(
        capsys, config, db, "monitor", "--plan", str(plan), "--yes", "--json", "--max-frames", "3"
    )
    assert code == 0, err
    data = json.loads(out)
    assert data["positioning"]["outcome"] == "aligned"
    assert data["monitoring"]["end"] == "dose_complete"
    with RecordStore.open(db) as store:
        first = store.positioning(data["positioning"]["run_id"]).iterations[0]
    # The patient is still in place: found within the tolerance, no repositioning (at most a
    # touch-up of a tenth of a millimetre, positioning's aim), where a scene that ignored the
    # chair would show the patient tens of mm away again.
    assert np.linalg.norm(first.tumour_beam_mm) < 0.5
    if first.move_translation_mm is not None:
        assert np.linalg.norm(first.move_translation_mm) < 0.5
    assert np.allclose(model.axes.as_tuple(), moved.as_tuple(), atol=0.5)
