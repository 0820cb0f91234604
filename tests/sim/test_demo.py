"""``spg demo``: the full simulated treatment meets the issue's figures for several seeds."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import pytest

from spg.cli import main
from spg.config import SimInterlockConfig, default_config
from spg.formats.plan import read_plan
from spg.sim.demo import DemoResult, DemoSettings, DemoStage, run_demo
from spg.sim.room import ChairLink
from spg.store import RecordStore
from spg.workflow.monitoring.run import MonitoringEnd

#: The keys ``spg demo --json`` must have (issue 6).
REQUIRED = {
    "calibration": None,
    "calibration_check": {"rmse_mm", "max_mm"},
    "system_check": {"passed", "max_discrepancy_mm"},
    "positioning": {
        "iterations",
        "transform_sigma0",
        "tumour_error_mm",
        "entry_axis_error_deg",
        "collimator_deg",
    },
    "monitoring": {
        "frames",
        "processing_ms_p50",
        "processing_ms_p99",
        "movement_frame",
        "beam_off_frame",
        "false_holds",
    },
}


def _check_figures(figures: dict) -> None:
    for key, inner in REQUIRED.items():
        assert key in figures, key
        if inner is not None:
            assert inner <= set(figures[key]), (key, inner - set(figures[key]))
    assert set(figures["calibration"]) == {"cam1", "cam2", "cam3"}
    for camera in figures["calibration"].values():
        assert {"accepted", "sigma0", "points"} <= set(camera)
        assert camera["accepted"] and camera["points"] >= 12
    p, m = figures["positioning"], figures["monitoring"]
    assert p["tumour_error_mm"] <= 0.5 and p["entry_axis_error_deg"] <= 0.5
    assert figures["system_check"]["passed"]
    assert m["movement_frame"] is not None
    # Beam off within a frame of the true movement, and never before the true displacement
    # exceeded the tolerance minus the measurement noise (no false hold).
    assert m["beam_off_frame"] is not None
    assert m["beam_off_frame"] <= m["movement_frame"] + 1
    assert m["false_holds"] == 0
    # The loop ran as the room's [monitoring] table asks: the scheduling was applied to its
    # threads (or its refusal recorded), never left as it was ("unchanged", 0 threads: the
    # cause of the false hold at frame 1 under CPU load, docs/MONITORING.md "Real time").
    realtime = m["realtime"]
    assert realtime["threads"] >= 3, realtime  # the loop, its grab worker, the permit keeper
    assert realtime["policy"] != "unchanged" or realtime["notes"], realtime
    assert figures["records"]["audit_ok"]


#: The permit's heartbeat allows for a test machine busy with other work (the loop's own timing
#: is the monitoring tests' and benchmark's business).
LENIENT = replace(
    default_config(), interlock=SimInterlockConfig(heartbeat_timeout_ms=2000.0, watchdog_ms=2000.0)
)


def _run(seed):
    return run_demo(
        DemoSettings(
            seed=seed, config=LENIENT, link=ChairLink.IN_PROCESS, movement_after_s=(0.3, 0.6)
        )
    )


@pytest.mark.slow
def test_demo_meets_the_figures_in_a_temporary_directory():
    result = _run(2)
    assert result.shortfalls() == []
    assert result.database is None and result.audit.ok
    _check_figures(json.loads(json.dumps(result.figures(), default=float)))

    # A fault before the movement is reported as what it is, with what the loop was refused.
    assert result.monitoring is not None
    held = replace(
        result.monitoring,
        end=MonitoringEnd.FAULT,
        movement_frame=None,
        beam_off_frame=1,
        reason="the interlock dropped the permit: heartbeat missed by 8 ms",
        realtime={**result.monitoring.realtime, "notes": ["SCHED_FIFO priority 50 not permitted"]},
    )
    (shortfall,) = replace(result, monitoring=held).shortfalls()
    assert shortfall.startswith("monitoring held the beam at frame 1 before the movement: the ")
    assert "heartbeat missed by 8 ms" in shortfall and "SCHED_FIFO priority 50" in shortfall


@pytest.mark.slow
def test_spg_demo_json_over_the_chair_protocol_keeps_its_records(tmp_path, capsys, monkeypatch):
    """The command itself, with the chair simulator on a pseudo-terminal (the default), and
    what it keeps: one run (a demo run is the suite's most expensive test) for both."""
    import spg.sim.demo

    real = spg.sim.demo.run_demo
    runs: list[tuple[DemoResult, list[DemoStage]]] = []

    def observed(settings, *, keep=None, database=None, progress=None):
        stages: list[DemoStage] = []

        def report(stage, done, total):
            stages.append(stage)
            if progress is not None:
                progress(stage, done, total)

        result = real(settings, keep=keep, database=database, progress=report)
        runs.append((result, stages))
        return result

    monkeypatch.setattr(spg.sim.demo, "run_demo", observed)

    # A user the system grants no real-time scheduling nor a lower nice value: the demo still
    # runs (the lenient heartbeat below) and says what the loop ran without, as `spg monitor`.
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse, raising=False)
    monkeypatch.setattr(os, "setpriority", refuse, raising=False)
    config = tmp_path / "room.toml"
    config.write_text(
        "[interlock]\nkind = 'sim'\nheartbeat_timeout_ms = 2000\nwatchdog_ms = 2000\n",
        encoding="utf-8",
    )
    keep = tmp_path / "kept"
    code = main(["demo", "--seed", "3", "--json", "--keep", str(keep), "--config", str(config)])
    out, err = capsys.readouterr()
    figures = json.loads(out)
    assert code == 0, figures["shortfalls"]
    assert "spg: note: monitoring loop scheduling: SCHED_FIFO priority 50 not permitted" in err
    assert figures["monitoring"]["realtime"]["policy"] == "unchanged"
    assert figures["shortfalls"] == []
    _check_figures(figures)
    moves = figures["positioning"]["iterations"] - 1  # the last determination moves nothing
    with RecordStore.open(keep / "spg-records.sqlite", create=False) as store:
        sent = [e.sent.split()[0] for e in store.chair_exchanges()]
    assert sent == ["$ZERO"] + ["$MOVE"] * moves

    # What the run kept: the records, the stations' files, the plan, the reports.
    ((result, stages),) = runs
    assert result.shortfalls() == []
    _check_figures(json.loads(json.dumps(result.figures(), default=float)))
    assert list(dict.fromkeys(stages)) == list(DemoStage)
    assert result.database == keep / "spg-records.sqlite"
    assert read_plan(keep / "plan.txt").reference_ids == result.positioning.plan.reference_ids
    assert sorted(p.name for p in (keep / "calibrations").iterdir()) == [
        "station-1.json",
        "station-2.json",
        "station-3.json",
    ]
    reports = {p.name for p in (keep / "reports").iterdir()}
    assert {"positioning.txt", "monitoring.txt", "residuals.png", "monitoring.png"} <= reports
    assert "Determination 1" in (keep / "reports" / "positioning.txt").read_text()
    # Every report ends with the run's one verification, the head its result carries.
    head = f"spg audit verify --head {result.audit.head_index}:{result.audit.head_hash}"
    for name in ("positioning.txt", "monitoring.txt", "system-check.txt"):
        assert head in (keep / "reports" / name).read_text(), name
    assert main(["audit", "verify", "--db", str(result.database)]) == 0


def test_keep_refuses_a_directory_of_another_seed(tmp_path, capsys):
    """Each seed is another simulated room: its files cannot continue another seed's run."""
    from spg.sim.demo import SEED_FILE, claim_directory

    kept = tmp_path / "kept"
    kept.mkdir()
    claim_directory(kept, 5)
    assert (kept / SEED_FILE).read_text(encoding="utf-8") == "5\n"
    claim_directory(kept, 5)  # the same seed again continues
    assert main(["demo", "--seed", "6", "--keep", str(kept)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"spg: error: {kept}: --keep: holds the demo run of seed 5")
    assert "needs its own directory" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in kept.iterdir()) == [SEED_FILE]  # nothing else written
