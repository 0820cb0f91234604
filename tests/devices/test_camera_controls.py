"""Gain and offset where a camera supports them: the simulated cameras, the OpenCV driver
(CAP_PROP_GAIN, CAP_PROP_BRIGHTNESS when the device reports them) and the rigs around them."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from spg.devices import opencv_camera
from spg.devices.protocols import AdjustableCameras, Frame
from spg.devices.rig import CombinedSource, GuardedRig
from spg.errors import DeviceFault, InputError
from spg.room.model import standard_room
from spg.sim.cameras import simulated_rig


class _Plain:
    """A frame source without controls."""

    cameras = ("plain",)

    def read(self) -> tuple[Frame, ...]:
        return (Frame("plain", 0, 0.0, np.zeros((4, 4), np.uint8)),)

    def close(self) -> None:
        pass


def test_simulated_gain_and_offset_change_the_grey_values() -> None:
    rig = simulated_rig(standard_room(), seed=3)
    assert isinstance(rig.source, AdjustableCameras)
    names = [c.name for c in rig.controls("cam1")]
    assert names == ["gain", "offset"]
    before = [f.image.astype(float) for f in rig.grab()]
    rig.set_control("cam1", "gain", 2.0)
    rig.set_control("cam1", "offset", 10.0)
    after = [f.image.astype(float) for f in rig.grab()]
    assert {c.name: c.value for c in rig.controls("cam1")} == {"gain": 2.0, "offset": 10.0}
    # cam1 is brighter everywhere below saturation; cam2 keeps its grey values.
    assert after[0].mean() > before[0].mean() + 10.0
    dark = before[0] < 100
    assert np.all(after[0][dark] >= 10.0)
    assert abs(after[1].mean() - before[1].mean()) < 2.0
    with pytest.raises(InputError, match=r"gain 9.0 is out of range \(0.25 to 4"):
        rig.set_control("cam1", "gain", 9.0)
    with pytest.raises(InputError, match="no exposure control"):
        rig.set_control("cam1", "exposure", 1.0)
    with pytest.raises(InputError, match="no camera 'cam9'"):
        rig.controls("cam9")


def test_a_source_without_controls_offers_none() -> None:
    rig = GuardedRig(_Plain())
    assert rig.controls("plain") == ()
    with pytest.raises(InputError, match="camera plain has no gain control"):
        rig.set_control("plain", "gain", 1.0)
    sim = simulated_rig(standard_room(), seed=1).source
    both = CombinedSource([_Plain(), sim], ["cam1", "plain", "cam2", "cam3"])
    assert both.controls("plain") == ()
    assert [c.name for c in both.controls("cam2")] == ["gain", "offset"]
    assert both.set_control("cam2", "offset", -5.0).value == -5.0
    with pytest.raises(InputError, match="no camera 'x'"):
        both.controls("x")


class _Capture:
    """A VideoCapture whose device reports only the properties in ``props``."""

    def __init__(self, props: dict[int, float], refuse: bool = False) -> None:
        self.props = dict(props)
        self.refuse = refuse

    def isOpened(self) -> bool:
        return True

    def get(self, prop: int) -> float:
        return self.props.get(prop, 0.0)  # OpenCV answers 0 for an unknown property

    def set(self, prop: int, value: float) -> bool:
        if prop not in self.props or (self.refuse and value != self.props[prop]):
            return False
        self.props[prop] = value
        return True

    def release(self) -> None:
        pass


def test_opencv_offers_only_what_the_device_reports(monkeypatch: pytest.MonkeyPatch) -> None:
    captures: dict[Any, _Capture] = {
        0: _Capture({cv2.CAP_PROP_GAIN: 0.0, cv2.CAP_PROP_BRIGHTNESS: 0.5}),
        1: _Capture({cv2.CAP_PROP_BRIGHTNESS: 128.0}, refuse=True),
        2: _Capture({}),
    }
    monkeypatch.setattr(opencv_camera, "_open_capture", lambda name, device: captures[device])
    source = opencv_camera.VideoCaptureSource([("a", 0), ("b", 1), ("c", 2)])
    assert isinstance(source, AdjustableCameras)
    assert [(c.name, c.value) for c in source.controls("a")] == [("gain", 0.0), ("offset", 0.5)]
    assert [c.name for c in source.controls("b")] == ["offset"]
    assert source.controls("c") == ()  # a device that reports neither: no controls offered
    assert source.set_control("a", "gain", 12.0).value == 12.0
    assert captures[0].props[cv2.CAP_PROP_GAIN] == 12.0
    with pytest.raises(InputError, match="camera c has no gain control"):
        source.set_control("c", "gain", 1.0)
    with pytest.raises(DeviceFault, match="camera b: the device refused offset 3"):
        source.set_control("b", "offset", 3.0)
    with pytest.raises(InputError, match="out of range"):
        source.set_control("a", "gain", float("nan"))
