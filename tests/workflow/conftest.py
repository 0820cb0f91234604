"""A simulated room with its records for the workflow tests (thesis-camera rasters: fast)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from spg.config import CameraPreset, RoomConfig, default_config
from spg.sim.room import ChairLink, SimulatedRoom
from spg.store import RecordStore
from spg.workflow.calibration import RoomCalibration, calibrate_room
from spg.workflow.context import WorkflowContext, WorkflowSettings
from spg.workflow.system_check import SystemCheck, run_system_check


def thesis_config() -> RoomConfig:
    """The default simulated room with the thesis' 512 × 512 cameras (cheap to render)."""
    base = default_config()
    return replace(base, cameras=tuple(replace(c, model=CameraPreset.THESIS) for c in base.cameras))


@dataclass
class Bench:
    sim: SimulatedRoom
    store: RecordStore
    ctx: WorkflowContext
    directory: Path

    def calibrate(self) -> RoomCalibration:
        result = calibrate_room(self.ctx)
        assert result.ok, result
        return result

    def check_system(self) -> SystemCheck:
        self.calibrate()
        check = run_system_check(self.ctx)
        assert check.passed, check.reason
        return check

    def new_context(self, settings: WorkflowSettings | None = None) -> WorkflowContext:
        """A fresh context on the same room and records (the session restored from them)."""
        return self.sim.context(self.store, self.directory / "calibrations", settings=settings)


BenchFactory = Callable[..., Bench]


@pytest.fixture
def make_bench(tmp_path: Path) -> Iterator[BenchFactory]:
    made: list[Bench] = []

    def make(
        seed: int = 0,
        *,
        settings: WorkflowSettings | None = None,
        link: ChairLink = ChairLink.IN_PROCESS,
        config: RoomConfig | None = None,
        ct_noise_mm: float = 0.1,
    ) -> Bench:
        directory = tmp_path / f"bench{len(made)}"
        directory.mkdir()
        sim = SimulatedRoom(
            config or thesis_config(), seed=seed, link=link, ct_noise_mm=ct_noise_mm
        )
        store = RecordStore.open(directory / "spg-records.sqlite")
        ctx = sim.context(store, directory / "calibrations", settings=settings)
        bench = Bench(sim, store, ctx, directory)
        made.append(bench)
        return bench

    yield make
    for bench in made:
        bench.sim.close()
        bench.store.close()
