"""A simulated room calibrated once per session, copied for every QA test (thesis cameras: fast).

The calibration is made in the healthy room; a test then rebuilds the same room (same seeds) with
the defect it wants, as ``spg qa … --sim-defect`` does in a later invocation.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from spg.config import RoomConfig, load_config
from spg.config.qa import QATolerances
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.calibration import calibrate_room
from spg.workflow.context import WorkflowContext
from spg.workflow.qa._measure import HOST_TOO_SLOW
from spg.workflow.qa.environment import QAEnvironment
from spg.workflow.qa.runner import run_qa
from spg.workflow.qa.types import Frequency, QAResult, QARun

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


#: A frame the simulated cameras deliver this long after its trigger, in real time, shows a host
#: too slow for them: the monitoring loop's frame-age limit and the simulated relay's heartbeat
#: timeout are 250 and 100 ms.
SLOW_HOST_LAG_S = 0.1


@dataclass
class HostWitness:
    """The simulated cameras' own record, in real-time mode, of how late they delivered each
    frame after its trigger and how many trigger times they skipped: the test's measure of the
    host, independent of what the QA check concludes.
    """

    lags_s: list[float] = field(default_factory=list)
    skipped: int = 0

    @property
    def slow(self) -> bool:
        """Whether the host measurably could not keep up with the cameras in real time."""
        return self.skipped > 0 or max(self.lags_s, default=0.0) > SLOW_HOST_LAG_S

    def __str__(self) -> str:
        worst = 1000 * max(self.lags_s, default=0.0)
        late = f"worst {worst:.0f} ms late, {self.skipped} skipped"
        return f"{len(self.lags_s)} real-time frames, {late}"


def watch_host(bench: QABench) -> HostWitness:
    """Record, from now on, how late the bench's simulated cameras deliver real-time frames."""
    cameras = bench.sim.cameras
    read = cameras.read
    witness = HostWitness()
    last: list[int] = []

    def timed() -> tuple[object, ...]:
        frames = read()
        if getattr(cameras, "_clock", None) is not None and frames:  # real time: monotonic
            witness.lags_s.append(time.monotonic() - frames[0].timestamp_s)
            index = frames[0].frame_number
            if last and index > last[-1] + 1:
                witness.skipped += index - last[-1] - 1
            last[:] = [index]
        else:
            last.clear()
        return frames

    cameras.read = timed  # type: ignore[method-assign]
    return witness


def not_judged(result: QAResult, host: HostWitness) -> bool:
    """Whether the latency test said the host was too slow to judge it — accepted only when the
    simulated cameras themselves measured the host too slow for real time.
    """
    if result.status != "not run":
        return False
    assert HOST_TOO_SLOW in result.detail, result.detail
    assert host.slow, f"not judged on a host that kept up ({host}): {result.detail}"
    return True


def by_name(run: QARun) -> dict[str, object]:
    """The run's results by test name."""
    return {r.name: r for r in run.results}
