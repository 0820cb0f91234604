"""``spg report …`` through ``spg.cli.main``: text to stdout or a file, plots, refusals."""

from __future__ import annotations

from spg.cli import main


def _run(capsys, *args):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_text_reports(records, capsys, tmp_path):
    db = str(records.path)
    code, out, _ = _run(capsys, "report", "calibration", str(records.calibrations[0]), "--db", db)
    assert code == 0 and out.startswith("DLT calibration")
    code, out, _ = _run(capsys, "report", "calibration-check", "--db", db)
    assert code == 0 and "Calibration check" in out and "(cam3)" in out
    code, out, _ = _run(capsys, "report", "system-check", str(records.system_check), "--db", db)
    assert code == 0 and "System check" in out
    target = tmp_path / "out" / "positioning.txt"
    code, out, _ = _run(
        capsys, "report", "positioning", str(records.positioning), "--db", db, "--out", str(target)
    )
    assert code == 0 and out.strip() == f"wrote {target}"
    assert "Determination 2" in target.read_text(encoding="utf-8")


def test_monitoring_report_and_plots(records, capsys, tmp_path):
    db = str(records.path)
    png = tmp_path / "trace.png"
    code, out, _ = _run(
        capsys, "report", "monitoring", str(records.monitoring), "--db", db, "--plot", str(png)
    )
    assert code == 0 and "Monitoring run" in out and png.stat().st_size > 1000
    res = tmp_path / "res.png"
    code, out, _ = _run(capsys, "report", "residuals", "--out", str(res), "--db", db)
    assert code == 0 and res.stat().st_size > 1000
    code, _, _ = _run(
        capsys,
        "report",
        "residuals",
        str(records.calibrations[1]),
        "--out",
        str(tmp_path / "one.png"),
        "--db",
        db,
    )
    assert code == 0


def test_refusals_name_the_problem(records, capsys, tmp_path):
    db = str(records.path)
    code, _, err = _run(capsys, "report", "calibration", "999", "--db", db)
    assert code == 2 and "no record 999" in err
    missing = tmp_path / "missing.sqlite"
    code, _, err = _run(capsys, "report", "system-check", "--db", str(missing))
    assert code == 2 and "no records database" in err and not missing.exists()
    code, _, err = _run(capsys, "report", "residuals", "--out", str(tmp_path / "r.gif"), "--db", db)
    assert code == 2 and "PNG" in err
