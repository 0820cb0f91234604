"""A treatment session that reports each stage once its records are committed, then monitors
until it is killed (driven by test_crash.py as a subprocess)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from spg.config import SimInterlockConfig
from spg.sim.room import ChairLink, SimulatedRoom
from spg.store import RecordStore
from spg.workflow.calibration import calibrate_room
from spg.workflow.monitoring.run import (
    MonitoringRecords,
    MonitoringReference,
    MonitoringSettings,
    run_monitoring,
)
from spg.workflow.positioning import position_patient
from spg.workflow.references import identify_references
from spg.workflow.system_check import run_system_check
from tests.workflow.conftest import thesis_config


def say(*words: object) -> None:
    print(*words, flush=True)


def main(directory: Path) -> None:
    # A permit heartbeat with room for a busy test machine: the run must last until it is killed.
    config = replace(thesis_config(), interlock=SimInterlockConfig(2000.0, 2000.0))
    sim = SimulatedRoom(config, seed=1, link=ChairLink.PTY)
    with RecordStore.open(directory / "spg-records.sqlite") as store:
        ctx = sim.context(store, directory / "calibrations")
        room = calibrate_room(ctx)
        for c in room.calibrations:
            say("calibration", c.calibration_id)
        assert room.check is not None
        say("calibration_check", room.check.check_id)
        say("system_check", run_system_check(ctx).check_id)
        result = position_patient(ctx, sim.plan, identify_references(ctx, sim.plan).confirm())
        say("positioning", result.run_id, result.outcome.value)
        last = result.last
        assert last is not None
        reference = MonitoringReference(
            target_ids=last.ids,
            targets_beam_mm=last.references_beam_mm,
            tumour_beam_mm=last.tumour_beam_mm,
            entry_beam_mm=last.entry_beam_mm,
            diameters_mm=9.0,
            seen=~np.isnan(result.image_mm[..., 0]),
        )
        names = ctx.camera_names
        run_monitoring(
            ctx.rig,
            sim.interlock(),
            [result.cameras[n] for n in names],
            reference,
            [result.thresholds[n] for n in names],
            permit_reason="crash test",
            settings=MonitoringSettings(batch_frames=20),
            records=MonitoringRecords(store, result.calibration_ids, result.run_id),
            progress=lambda done: say("frames", done),
        )


if __name__ == "__main__":
    main(Path(sys.argv[1]))
