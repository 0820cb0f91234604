"""``spg qa`` end to end: runs, JSON, defects, acknowledgement, trend, report, bad input."""

from __future__ import annotations

import json

from spg.cli import main
from spg.cli._operator import TerminalOperator, parse_numbers
from spg.workflow.operator import Entry
from tests.cli.test_records import pdf_text


def _run(capsys, room, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_spg_qa_from_a_defect_to_its_acknowledgement(qa_bench, capsys, tmp_path):
    bench = qa_bench()
    bench.store.close()
    room = ["--config", str(bench.directory / "room.toml")]
    db = ["--db", str(bench.directory / "spg-records.sqlite")]

    code, out, _ = _run(capsys, bench, "qa", "daily", *room, *db, "--test", "calibration-rmse",
                        "--json")  # fmt: skip
    assert code == 0
    data = json.loads(out)
    assert data["passed"] is True and data["frequency"] == "daily"
    assert data["audit"]["status"] == "verified" and len(data["audit"]["head_hash"]) == 64
    assert set(data["tests"][0]) == {
        "name", "passed", "status", "value", "tolerance", "unit", "detail"
    }  # fmt: skip

    code, out, _ = _run(capsys, bench, "qa", "daily", *room, *db, "--test", "calibration-rmse",
                        "--sim-defect", "scaled-control-frame", "--json",
                        "--report", str(tmp_path / "rep"))  # fmt: skip
    assert code == 1
    failed = json.loads(out)
    assert failed["passed"] is False and failed["tests"][0]["name"] == "calibration-rmse"
    run = failed["run_id"]
    assert (tmp_path / "rep" / f"qa-{run}.html").is_file()
    text = (tmp_path / "rep" / f"qa-{run}.txt").read_text(encoding="utf-8")
    assert "FAIL" in text and failed["audit"]["head_hash"] in text.replace("\n", "")

    code, _, err = _run(capsys, bench, "system-check", *room, *db)
    assert f"daily QA run {run}" in err and "not acknowledged" in err

    code, out, _ = _run(capsys, bench, "qa", "acknowledge", str(run), *db, "--reason",
                        "frame re-surveyed", "--physicist", "A. Physicist")  # fmt: skip
    assert code == 0 and "acknowledged by A. Physicist" in out
    code, _, err = _run(capsys, bench, "system-check", *room, *db)
    assert "daily QA" not in err

    plot = tmp_path / "trend.png"
    code, out, _ = _run(capsys, bench, "qa", "trend", "calibration-rmse", *db, "--plot",
                        str(plot), "--json")  # fmt: skip
    assert code == 0 and plot.read_bytes()[:4] == b"\x89PNG"
    assert [r["passed"] for r in json.loads(out)["runs"]] == [True, False]

    report = tmp_path / "run.html"
    code, _, _ = _run(capsys, bench, "qa", "report", str(run), *db, "--out", str(report))
    assert code == 0 and "Acknowledged" in report.read_text(encoding="utf-8")
    pdf = tmp_path / "run.pdf"
    code, _, _ = _run(capsys, bench, "qa", "report", str(run), *db, "--out", str(pdf))
    text = " ".join(pdf_text(pdf.read_bytes()).split())
    assert code == 0 and f"SPG daily QA, run {run}" in text and "Acknowledged" in text
    assert "calibration-rmse" in text and "FAILED" in text
    assert main(["audit", "verify", *db]) == 0


def test_spg_qa_bad_input_is_one_line_and_exit_2(qa_bench, capsys):
    bench = qa_bench()
    bench.store.close()
    db = ["--db", str(bench.directory / "spg-records.sqlite")]
    for args, message in [
        (["qa", "daily", *db, "--test", "nope"], "no QA test 'nope'"),
        (["qa", "daily", *db, "--sim-defect", "gremlins"], "unknown defect 'gremlins'"),
        (["qa", "trend", "interlock", *db], "no stored result of QA test 'interlock'"),
        (["qa", "acknowledge", "99", *db, "--reason", "x"], "no record 99 in qa runs"),
        (["qa", "report", "1", *db, "--out", "r.doc"], "give a .txt, .html or .pdf file"),
        (["qa", "annual", *db, "--measured-offset", "0.2 0.1"], "expected 3 finite numbers"),
    ]:
        code, _, err = _run(capsys, bench, *args)
        assert code == 2, args
        assert err.startswith("spg: error: ") and message in err, err
        assert "Traceback" not in err


def test_spg_qa_list(capsys):
    assert main(["qa", "list", "--json"]) == 0
    tests = json.loads(capsys.readouterr().out)["tests"]
    assert {t["frequency"] for t in tests} == {"daily", "monthly", "annual"}
    assert any(t["name"] == "beam-hold-latency" and t["source"] == "TG-142" for t in tests)


def test_the_terminal_takes_a_measured_offset_from_its_option_never_a_default():
    entry = Entry.HIDDEN_TARGET_OFFSET
    given = TerminalOperator(yes=True, simulated=False, interactive=False,
                             values={entry: parse_numbers("0.2, -0.1 0.4", 3)})  # fmt: skip
    assert given.enter(entry, "") == (0.2, -0.1, 0.4)
    assert TerminalOperator(yes=True, simulated=False, interactive=False).enter(entry, "") is None
