"""Handing a room's devices to the monitoring process and taking them back
(spg.console.handover, spg.console.rig), on a stand-in room whose devices refuse any use once
closed — the real devices' hand-over runs end to end in tests/assembly/test_mixed_room.py.

Camera controls set while a run holds the cameras go to that run, are kept for the room's
return, and a console that closes during a run does not open its room again.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import pytest

from spg.console import handover as handover_module
from spg.console.handover import RoomHandover
from spg.console.rig import ConsoleRig
from spg.console.server import ConsoleServer
from spg.devices.protocols import CameraControl
from spg.errors import DeviceFault, InputError, SPGError, StageRefused


class _Rig:
    """A rig with one adjustable camera that refuses every use once closed."""

    cameras = ("cam1",)

    def __init__(self, refuse: bool = False) -> None:
        self.gain = CameraControl("gain", 1.0, 0.0, 8.0, unit="×")
        self.closed = False
        self.refuse = refuse

    def _open(self) -> None:
        if self.closed:
            raise DeviceFault("camera cam1 is closed")

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        self._open()
        return (self.gain,)

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        self._open()
        if self.refuse:
            raise DeviceFault("camera cam1 does not answer")
        self.gain = replace(self.gain, value=value)
        return self.gain

    def grab(self) -> tuple[Any, ...]:
        self._open()
        return ()

    def close(self) -> None:
        self.closed = True


class _Room:
    def __init__(self, rig: _Rig) -> None:
        self.rig = rig
        self.qa_environment = object()

    def context(self, store: Any, directory: Any, *, operator: str) -> Any:
        return SimpleNamespace(rig=self.rig, setup=object(), chair=object())

    def close(self) -> None:
        self.rig.close()


class _Rooms(list[_Room]):
    """Every room opened, the console's at start first; ``queued`` rigs go to the next ones."""

    def __init__(self) -> None:
        super().__init__([_Room(_Rig())])
        self.queued: list[_Rig] = []

    def open_room(self, config: Any, *, seed: int) -> _Room:
        self.append(_Room(self.queued.pop(0) if self.queued else _Rig()))
        return self[-1]


@pytest.fixture
def rooms(monkeypatch: pytest.MonkeyPatch) -> _Rooms:
    """The rooms handover.open_room opens."""
    opened = _Rooms()
    monkeypatch.setattr(handover_module, "open_room", opened.open_room)
    return opened


class _Treatment:
    """The run holding the cameras: records the controls it is sent."""

    def __init__(self) -> None:
        self.running = True
        self.sent: list[dict[str, Any]] = []
        self.refuse = False

    def command(self, name: str, args: dict[str, Any]) -> bool:
        if not self.running:
            return False
        if self.refuse:
            raise SPGError("camera cam1: gain cannot be set now")
        self.sent.append(args)
        return True


def _console(rooms: _Rooms) -> Any:
    first = rooms[0]
    console = SimpleNamespace(
        config=SimpleNamespace(simulated=False),
        settings=SimpleNamespace(seed=0, calibration_dir=None),
        store=None,
        room=first,
        sim=None,
        rig=ConsoleRig(first.rig),
        ctx=SimpleNamespace(
            operator="console", setup=None, camera_names=("cam1",), slot=lambda **_: None
        ),
        stages=SimpleNamespace(chair=SimpleNamespace(inner=None)),
        qa=SimpleNamespace(chair=None, environment=None),
        treatment=_Treatment(),
        audited=[],
    )
    console.handover = RoomHandover(console)
    console.require = lambda *_: None
    console.audit = lambda viewer, action, detail: console.audited.append((action, detail))
    return console


def _set(console: Any, value: float) -> dict[str, Any]:
    """The console's camera-control route (ConsoleServer.set_camera_control) on the stand-in."""
    viewer = SimpleNamespace(name="terry")
    return ConsoleServer.set_camera_control(console, viewer, "cam1", "gain", value)  # type: ignore[arg-type]


def test_a_control_set_during_a_run_goes_to_the_run_and_comes_back(rooms: _Rooms) -> None:
    console = _console(rooms)
    console.handover.release()
    assert rooms[0].rig.closed and console.rig.handed_over
    assert console.rig.controls("cam1")[0].value == 1.0  # shown as kept, not read from a closed rig
    with pytest.raises(StageRefused, match="held by the monitoring process"):
        console.rig.set_control("cam1", "gain", 2.0)

    assert _set(console, 2.5)["value"] == 2.5  # before: set on the closed rig, refused
    assert console.treatment.sent == [{"camera": "cam1", "name": "gain", "value": 2.5}]
    assert console.rig.controls("cam1")[0].value == 2.5
    with pytest.raises(InputError, match="out of range"):
        _set(console, 9.0)  # checked here, never sent
    console.treatment.refuse = True
    with pytest.raises(SPGError, match="cannot be set now"):
        _set(console, 3.0)
    assert console.rig.controls("cam1")[0].value == 2.5  # a refused value is not kept
    assert [a for a, _ in console.audited] == ["live view: camera control set"]

    console.treatment.running = False
    console.handover.reopen()
    assert not console.handover.released and not console.rig.handed_over
    assert rooms[1].rig.gain.value == 2.5  # before: the value at the hand-over (1.0) came back
    assert console.rig.controls("cam1")[0].value == 2.5


def test_a_control_after_the_run_ended_is_set_on_the_room_again(rooms: _Rooms) -> None:
    console = _console(rooms)
    console.handover.release()
    console.treatment.running = False  # the run ended; its room could not be opened again yet
    assert _set(console, 4.0)["value"] == 4.0
    assert not console.handover.released and rooms[1].rig.gain.value == 4.0
    assert console.treatment.sent == []


def test_a_camera_that_refuses_its_value_leaves_the_room_released(rooms: _Rooms) -> None:
    console = _console(rooms)
    console.handover.release()
    console.handover.keep_control("cam1", "gain", 2.0, lambda: True)
    rooms.queued.append(_Rig(refuse=True))
    with pytest.raises(DeviceFault, match="does not answer"):
        console.handover.reopen()
    # Before, the console's rig was rebound to the refusing room (closed at once) and the kept
    # values were lost with it.
    assert rooms[1].rig.closed and console.handover.released and console.rig.handed_over
    assert console.rig.kept_controls() == {"cam1": {"gain": 2.0}}
    console.handover.require()  # the next stage tries again
    assert rooms[2].rig.gain.value == 2.0 and console.rig.inner is rooms[2].rig


def test_a_console_closing_during_a_run_does_not_open_its_room_again(rooms: _Rooms) -> None:
    console = _console(rooms)
    console.handover.release()
    console.handover.close()  # the console shuts down while the run's process holds the room
    console.handover.reopen()  # the process has ended: before, the room was opened again
    assert len(rooms) == 1 and console.handover.released
    with pytest.raises(DeviceFault, match="the console is closing"):
        console.handover.require()
    with pytest.raises(DeviceFault, match="no monitoring run can start"):
        console.handover.release()
