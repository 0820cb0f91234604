"""A failed daily QA is shown until acknowledged, and refuses patient stages in a configured
room."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from spg.errors import StageRefused
from spg.store import RecordStore
from spg.workflow.qa_gate import qa_notice, require_daily_qa

FAILED = [{"name": "interlock", "passed": False, "value": 180.0, "tolerance": 100.0,
           "unit": "ms", "detail": "slow"}]  # fmt: skip
PASSED = [{"name": "interlock", "passed": True, "value": 1.0, "tolerance": 100.0,
           "unit": "ms", "detail": "ok"}]  # fmt: skip


def _record(store: RecordStore, results: list[dict[str, object]], frequency: str = "daily") -> int:
    return store.record_qa_run(
        frequency=frequency, room="room", operator="op", simulated=False, results=results
    )


def test_a_failed_daily_qa_is_shown_until_a_physicist_acknowledges_it(tmp_path):
    with RecordStore.open(tmp_path / "r.sqlite") as store:
        assert qa_notice(store) is None
        _record(store, FAILED, "monthly")
        assert qa_notice(store) is None  # only the daily QA gates the stages
        run = _record(store, FAILED)
        notice = qa_notice(store)
        assert notice is not None
        assert f"daily QA run {run}" in notice and "FAILED (interlock)" in notice
        assert f"spg qa acknowledge {run}" in notice
        store.acknowledge_qa(run, physicist="A. Physicist", reason="relay replaced")
        assert qa_notice(store) is None
        _record(store, FAILED)
        assert qa_notice(store) is not None  # a new failure needs its own review
        _record(store, PASSED)
        assert qa_notice(store) is None


def test_patient_stages_are_refused_only_in_a_configured_room(tmp_path):
    with RecordStore.open(tmp_path / "r.sqlite") as store:
        run = _record(store, FAILED)
        simulated = SimpleNamespace(store=store, qa_required=False)
        require_daily_qa(simulated, "positioning")  # type: ignore[arg-type]
        configured = SimpleNamespace(store=store, qa_required=True)
        with pytest.raises(StageRefused, match=f"positioning refused: daily QA run {run}"):
            require_daily_qa(configured, "positioning")  # type: ignore[arg-type]
        store.acknowledge_qa(run, physicist="A. Physicist", reason="reviewed")
        require_daily_qa(configured, "positioning")  # type: ignore[arg-type]
