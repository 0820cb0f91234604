"""A simulated room calibrated once per session, copied for every QA test (thesis cameras: fast).

The calibration is made in the healthy room; a test then rebuilds the same room (same seeds) with
the defect it wants, as ``spg qa … --sim-defect`` does in a later invocation.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from spg.config import RoomConfig, load_config
from spg.config.qa import QATolerances
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.calibration import calibrate_room
from spg.workflow.context import WorkflowContext
from spg.workflow.qa.environment import QAEnvironment
from spg.workflow.qa.runner import run_qa
from spg.workflow.qa.types import Frequency, QARun

ROOM_TOML = "".join(
    f'[[cameras]]\nname = "cam{i}"\nstation = {i}\nchannel = {i - 1}\nmodel = "thesis"\n'
    f"seed = {i}\n"
    for i in (1, 2, 3)
)

#: Fewer crossings than the default programme: the suite stays fast.
FAST = QATolerances(latency_speeds_mm_s=(20.0,), latency_repeats=1)


@dataclass
class QABench:
    directory: Path
    config: RoomConfig
    sim: SimulatedRoom
    store: RecordStore
    ctx: WorkflowContext
    env: QAEnvironment

    def run(self, frequency: Frequency, *tests: str, tolerances: QATolerances = FAST) -> QARun:
        return run_qa(self.ctx, self.env, frequency, tests=tests, tolerances=tolerances)


@pytest.fixture(scope="session")
def calibrated_room(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("qa-calibrated")
    (directory / "room.toml").write_text(ROOM_TOML, encoding="utf-8")
    sim = SimulatedRoom(load_config(directory / "room.toml"), seed=0)
    try:
        with RecordStore.open(directory / "spg-records.sqlite") as store:
            ctx = sim.context(store, directory / "spg-calibrations")
            assert calibrate_room(ctx).ok
    finally:
        sim.close()
    return directory


@pytest.fixture
def qa_bench(calibrated_room: Path, tmp_path: Path) -> Iterator[Callable[..., QABench]]:
    made: list[QABench] = []

    def make(
        defects: Sequence[str] = (), *, fresh: bool = False, time_scale: float = 50.0
    ) -> QABench:
        directory = tmp_path / f"room{len(made)}"
        if fresh:
            directory.mkdir()
            shutil.copy(calibrated_room / "room.toml", directory / "room.toml")
        else:
            shutil.copytree(calibrated_room, directory)
        config = load_config(directory / "room.toml")
        sim = SimulatedRoom(config, seed=0, time_scale=time_scale)
        env = sim.qa_environment(defects)
        store = RecordStore.open(directory / "spg-records.sqlite")
        ctx = sim.context(store, directory / "spg-calibrations", operator="qa tester")
        bench = QABench(directory, config, sim, store, ctx, env)
        made.append(bench)
        return bench

    yield make
    for bench in made:
        bench.sim.close()
        bench.store.close()


def by_name(run: QARun) -> dict[str, object]:
    """The run's results by test name."""
    return {r.name: r for r in run.results}
