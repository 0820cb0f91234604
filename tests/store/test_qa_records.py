"""QA runs in the record store: written once with their results, audited, never changed."""

from __future__ import annotations

import sqlite3

import pytest

from spg.errors import InputError
from spg.store import RecordStore


def _result(name: str = "static-position", passed: bool = True, value: float | None = 0.2):
    return {"name": name, "passed": passed, "value": value, "tolerance": 1.0, "unit": "mm",
            "detail": "from 8 targets"}  # fmt: skip


def test_a_run_round_trips_and_is_covered_by_the_audit(tmp_path):
    path = tmp_path / "r.sqlite"
    with RecordStore.open(path) as store:
        run = store.record_qa_run(
            frequency="daily", room="NAC", operator="qa", simulated=True,
            results=[_result(), _result("interlock", False, None)],
        )  # fmt: skip
        stored = store.qa_run(run)
        assert not stored.passed and stored.room == "NAC"
        assert [(r.name, r.passed, r.value) for r in stored.results] == [
            ("static-position", True, 0.2),
            ("interlock", False, None),
        ]
        assert store.latest_qa_run("daily") == stored
        assert store.latest_qa_run("monthly") is None
        ack = store.acknowledge_qa(run, physicist="A. Physicist", reason="checked")
        assert store.qa_acknowledgements(run)[0].id == ack
        assert [p[1] for p in store.qa_trend("static-position")] == [run]
        assert store.verify().ok
    raw = sqlite3.connect(path)
    try:
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            raw.execute("UPDATE qa_results SET passed = 1")
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            raw.execute("DELETE FROM qa_acknowledgements")
    finally:
        raw.close()


def test_dishonest_or_empty_runs_are_refused(tmp_path):
    with RecordStore.open(tmp_path / "r.sqlite") as store:
        with pytest.raises(InputError, match="at least one result"):
            store.record_qa_run(frequency="daily", room="r", operator="o", simulated=True,
                                results=[])  # fmt: skip
        with pytest.raises(InputError, match=r"results\[0\].passed: passed but 2.0"):
            store.record_qa_run(frequency="daily", room="r", operator="o", simulated=True,
                                results=[_result(value=2.0)])  # fmt: skip
        with pytest.raises(InputError, match="frequency"):
            store.record_qa_run(frequency="weekly", room="r", operator="o", simulated=True,
                                results=[_result()])  # fmt: skip
        run = store.record_qa_run(frequency="daily", room="r", operator="o", simulated=True,
                                  results=[_result()])  # fmt: skip
        with pytest.raises(InputError, match="passed: there is nothing to acknowledge"):
            store.acknowledge_qa(run, physicist="p", reason="r")
        with pytest.raises(InputError, match="--reason"):
            store.acknowledge_qa(run, physicist="p", reason="")
        assert store.qa_runs() == (store.qa_run(run),)
