"""The guarded rig over combined frame sources."""

import pytest

from spg.devices.recording import RecordingSource, write_recording
from spg.devices.rig import CombinedSource
from spg.errors import InputError
from spg.room.model import standard_room
from spg.sim.cameras import SimulatedCameras

from .frames import noise_frames


def test_combined_source_orders_cameras(tmp_path):
    room = standard_room()
    sim = SimulatedCameras(room, seed=1)
    write_recording(tmp_path, noise_frames(2, cams=("extra",), shape=(512, 512)))
    combined = CombinedSource([RecordingSource(tmp_path), sim], ("cam1", "extra", "cam2", "cam3"))
    frames = combined.read()
    assert [f.camera for f in frames] == ["cam1", "extra", "cam2", "cam3"]
    with pytest.raises(InputError, match="do not match"):
        CombinedSource([sim], ("cam1",))
