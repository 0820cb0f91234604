"""Simulated cameras with the chair and the relay on their real transports (issue 11).

``spg sim chair`` (a pty, driven by the serial chair driver) and ``spg sim interlock`` (Modbus
TCP) serve their simulators while the cameras are simulated: the stages run end to end, and the
simulated scene follows the position the chair reports at each grab — so ``spg monitor`` after
``spg position`` finds the patient in place and needs no move.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.config import load_config
from spg.console.server import ConsoleServer, ConsoleSettings
from spg.console.treatment import BeamPermit
from spg.console.users import Role, Viewer
from spg.formats.plan import write_plan
from spg.room.chair import ChairAxes
from spg.room.head import make_plan, standard_head
from spg.sim.chair import ChairModel
from spg.sim.chair_pty import LinkFault, PtyChairServer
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


@dataclass
class MixedRoom:
    """The served chair and relay, the room.toml naming them and its calibrated records."""

    chair: ChairModel
    chair_server: PtyChairServer
    relay: ModbusRelaySimulator
    config: Path
    db: Path
    plan: Path
    cli_monitoring_id: int | None = None  # spg monitor's run, once a test made one


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MixedRoom]:
    """Calibrated and system-checked by the command line (shared by this module's tests)."""
    tmp = tmp_path_factory.mktemp("mixed")
    model = ChairModel(speed_mm_s=400.0, speed_deg_s=60.0)  # a quick chair: the test waits for it
    with (
        PtyChairServer(model) as chair,
        ModbusRelaySimulator(RelayModule(10.0), coil=1, unit=2) as relay,
    ):
        models = {1: "thesis", 2: "thesis", 3: "thesis"}
        cameras = "".join(CAMERA.format(i=i, c=i - 1, model=models[i]) for i in (1, 2, 3))
        config = tmp / "room.toml"
        config.write_text(
            ROOM.format(chair=chair.path, port=relay.port, cameras=cameras), encoding="utf-8"
        )
        plan = tmp / "plan.txt"
        write_plan(plan, make_plan(standard_head(), np.random.default_rng(0), ct_noise_mm=0.1))
        room = MixedRoom(model, chair, relay, config, tmp / "records.sqlite", plan)
        args = ("--config", str(config), "--db", str(room.db), "--operator", "A. Physicist")
        # The simulated cameras see the control frame; the check drives the served chair to zero.
        assert main(["calibrate-room", "--yes", *args]) == 0
        assert main(["system-check", "--yes", *args]) == 0
        assert model.axes == ChairAxes()
        yield room


def _run(capsys, room: MixedRoom, *args: str) -> tuple[int, str, str]:
    code = main(
        [*args, "--config", str(room.config), "--db", str(room.db), "--operator", "A. Physicist"]
    )
    out = capsys.readouterr()
    return code, out.out, out.err


def test_stages_with_simulated_cameras_and_real_transports(mixed: MixedRoom, capsys) -> None:
    model, plan = mixed.chair, str(mixed.plan)
    code, out, err = _run(capsys, mixed, "position", "--plan", plan, "--yes", "--json")
    assert code == 0, err
    its = json.loads(out)["positioning"]["iterations"]
    assert its[0]["move"] is not None and its[-1]["within_tolerance"]
    moved = model.axes
    assert moved != ChairAxes()  # the chair process moved, and the scene followed it

    code, out, err = _run(
        capsys, mixed, "monitor", "--plan", plan, "--yes", "--json", "--max-frames", "3"
    )
    assert code == 0, err
    data = json.loads(out)
    assert data["positioning"]["outcome"] == "aligned"
    assert data["monitoring"]["end"] == "dose_complete"
    mixed.cli_monitoring_id = data["monitoring"]["monitoring_id"]
    with RecordStore.open(mixed.db) as store:
        first = store.positioning(data["positioning"]["run_id"]).iterations[0]
    # The patient is still in place: found within the tolerance, no repositioning (at most a
    # touch-up of a tenth of a millimetre, positioning's aim), where a scene that ignored the
    # chair would show the patient tens of mm away again.
    assert np.linalg.norm(first.tumour_beam_mm) < 0.5
    if first.move_translation_mm is not None:
        assert np.linalg.norm(first.move_translation_mm) < 0.5
    assert np.allclose(model.axes.as_tuple(), moved.as_tuple(), atol=0.5)


def _wait(what: str, condition: Callable[[], bool], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def _position(server: ConsoleServer, viewer: Viewer) -> None:
    """Choose the plan and position through the console, confirming every chair move."""
    st = server.stages
    key = next(iter(st.plans))
    server.run_stage(viewer, "positioning: plan chosen", lambda: st.identify(key))
    assert server.rig.owner.acquire(timeout=30.0)
    server.handover.require()
    st.start_positioning(None, server.rig.owner.release)
    while st.positioning_running():
        if st.chair.pending is not None:
            st.chair.decide(True, viewer.name)
        time.sleep(0.02)
    assert st.positioned is not None and st.positioned.aligned, st.positioning_error


def test_console_monitoring_hands_the_devices_to_its_process(mixed: MixedRoom, capsys) -> None:
    """The console's monitoring process opens the served chair and relay itself (the console
    released them): permit ON on the relay, Stop opens it, a chair fault holds, and the console
    takes the devices back after each run."""
    base = load_config(mixed.config)
    # A nice value, not real time: the tests check behaviour, not the loop's timing (conftest).
    config = replace(base, monitoring=replace(base.monitoring, scheduling="nice"))
    server = ConsoleServer(
        config,
        ConsoleSettings(
            database=mixed.db,
            calibration_dir=mixed.db.parent / "spg-calibrations",
            plan_files=(mixed.plan,),
        ),
    )
    try:
        server.users.add_user("terry", Role.THERAPIST, "correct horse battery", by="test")
        _, terry = server.users.login("terry", "correct horse battery", "127.0.0.1")
        tr, contact = server.treatment, mixed.relay.module.contact
        _position(server, terry)

        server.start_monitoring(terry)
        _wait("permit ON on the relay", lambda: tr.permit() is BeamPermit.ON and contact())
        assert server.handover.released  # the console holds neither the chair nor the relay
        # A gain set now goes to the process holding the cameras and comes back with them.
        assert server.set_camera_control(terry, "cam1", "gain", 1.5)["value"] == 1.5
        tr.stop(terry.name)
        _wait("the run's end", lambda: not tr.running)
        assert not contact() and tr.permit() is BeamPermit.HELD
        assert not server.handover.released  # taken back before the next stage
        assert {c.name: c.value for c in server.rig.controls("cam1")}["gain"] == 1.5
        assert any("took the room's devices back" in e.text for e in tr.events)
        stopped = tr.summary
        assert stopped is not None and stopped.end.value == "operator_stop"

        # A device fault in the monitoring process holds the beam as in spg monitor: the chair
        # stops answering, the scene's grab (which asks the chair where it is) fails.
        server.start_monitoring(terry)
        _wait("permit ON again", lambda: tr.permit() is BeamPermit.ON and contact())
        mixed.chair_server.link_fault = LinkFault.MUTE
        try:
            _wait("the hold", lambda: not tr.running)
        finally:
            mixed.chair_server.link_fault = LinkFault.NONE
        assert not contact() and tr.permit() is BeamPermit.HELD
        held = tr.summary
        assert held is not None and held.held and held.end.value != "operator_stop", held

        if mixed.cli_monitoring_id is None:  # this test alone: spg monitor's run to compare
            code, out, err = _run(
                capsys,
                mixed,
                "monitor",
                "--plan",
                str(mixed.plan),
                "--yes",
                "--json",
                "--max-frames",
                "3",
            )
            assert code == 0, err
            mixed.cli_monitoring_id = json.loads(out)["monitoring"]["monitoring_id"]
        with RecordStore.open(mixed.db) as store:
            cli = store.monitoring(mixed.cli_monitoring_id)
            stop_run = store.monitoring(stopped.monitoring_id)
            fault_run = store.monitoring(held.monitoring_id)
            on = [c.state for c in store.permit_changes(monitoring_id=fault_run.id)]
        # The records are spg monitor's: the same settings (windows from the targets' true
        # diameters in this room) as the command line's run in the same room.
        for key in set(cli.settings) - {"max_frames", "beam_on_s", "realtime"}:  # nice here
            assert stop_run.settings[key] == cli.settings[key], key
        assert fault_run.summary is not None and fault_run.summary.end is held.end
        assert stop_run.summary is not None and stop_run.summary.end is stopped.end
        assert on[0].value == "on" and on[-1].value != "on"

        # The mute chair could not be opened again when the run ended; the next stage tries
        # again and has the chair and the cameras back (the scene asks the chair).
        log = [e.text for e in server.treatment.events]
        assert any("could not be opened again after monitoring" in t for t in log), log
        assert server.handover.released
        server.handover.require()  # what every stage does first
        assert server.stages.chair.position() == mixed.chair.axes
        assert len(server.rig.grab()) == 3
    finally:
        server.close()
