"""QA reports: text, HTML, and the trend plot with its tolerance band."""

from __future__ import annotations

import datetime as dt

import pytest

from spg.errors import InputError
from spg.report.qa import qa_html_report, qa_text_report, qa_trend_plot
from spg.store.write_qa import QAAcknowledgementRecord, QAResultRecord, QARunRecord

T0 = dt.datetime(2026, 12, 1, 7, 30, tzinfo=dt.UTC)
GOOD = QAResultRecord("interlock", True, 3.2, 100.0, "ms", "read back open after 3.2 ms")
BAD = QAResultRecord("interlock", False, 180.0, 100.0, "ms", "slow <relay>")


def test_a_failed_run_reads_as_failed_until_acknowledged():
    run = QARunRecord(4, T0, "daily", "NAC", "qa", True, False, (BAD,))
    text = qa_text_report(run)
    assert "SPG daily QA, run 4" in text and "FAILED" in text and "FAIL" in text
    assert "spg qa acknowledge 4" in text
    ack = QAAcknowledgementRecord(1, T0, 4, "A. Physicist", "relay replaced")
    assert "by A. Physicist: relay replaced" in qa_text_report(run, [ack])
    page = qa_html_report(run, [ack])
    assert page.startswith("<!DOCTYPE html>") and "slow &lt;relay&gt;" in page
    assert "relay replaced" in page


def test_the_trend_plot_is_a_png_and_refuses_nonsense(tmp_path):
    points = [(T0 + dt.timedelta(days=k), k + 1, r) for k, r in enumerate([GOOD, GOOD, BAD])]
    out = qa_trend_plot(points, tmp_path / "trend.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(InputError, match="PNG"):
        qa_trend_plot(points, tmp_path / "trend.pdf")
    with pytest.raises(InputError, match="no stored results"):
        qa_trend_plot([], tmp_path / "t.png")
    other = QAResultRecord("end-to-end", True, 0.2, 1.0, "mm", "")
    with pytest.raises(InputError, match="several tests"):
        qa_trend_plot([*points, (T0, 9, other)], tmp_path / "t.png")
