"""The example project of ``spg survey`` and ``spg bundle`` runs as its README documents."""

from __future__ import annotations

import json
import math
import re
import runpy
import shlex
import shutil
from pathlib import Path

import pytest

from spg.cli import main

PROJECT = Path(__file__).resolve().parents[1] / "examples" / "bundle-survey"


def _documented_commands() -> list[list[str]]:
    text = (PROJECT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```console\n(.*?)```", text, flags=re.S)
    lines = [ln[2:] for block in blocks for ln in block.splitlines() if ln.startswith("$ ")]
    assert lines[0] == "cd examples/bundle-survey"
    commands = []
    for line in lines[1:]:
        words = shlex.split(line)
        assert words[:4] == ["uv", "run", "--frozen", "spg"], line
        commands.append(words[4:])
    return commands


def test_the_documented_commands_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    work = tmp_path / "bundle-survey"
    shutil.copytree(PROJECT, work)
    monkeypatch.chdir(work)
    commands = _documented_commands()
    assert {c[0] for c in commands} == {"survey", "bundle"}
    outputs = {}
    for args in commands:
        assert main(args) == 0, args
        outputs[" ".join(args)] = capsys.readouterr().out
    survey_text = (work / "survey-report.txt").read_text(encoding="utf-8")
    assert survey_text.startswith("THEODOLITE SURVEY") and "converged yes" in survey_text
    report = (work / "bundle-report.txt").read_text(encoding="utf-8")
    assert report.startswith("BUNDLE ADJUSTMENT network.json") and "converged yes" in report
    survey = json.loads(outputs["survey stations.txt angles.txt --json --report survey-report.txt"])
    truth = {
        line.split()[0]: [float(v) for v in line.split()[1:]]
        for line in (work / "truth.txt").read_text(encoding="utf-8").splitlines()
        if not line.startswith("#")
    }
    assert survey["converged"] and len(survey["targets"]) == 40
    errors = [math.dist([t["X"], t["Y"], t["Z"]], truth[n]) for n, t in survey["targets"].items()]
    assert max(errors) < 0.5 and 1.0 < survey["sigma0_arcsec"] < 3.0
    assert len(survey["orientation_only"]) == 6
    bundle = json.loads(outputs["bundle network.json --json --report bundle-report.txt"])
    camera = bundle["cameras"]["cam"]
    assert bundle["converged"] and len(bundle["points"]) == 40
    assert abs(camera["c"] + 25.0) < 3 * camera["std"]["c"]
    assert abs(camera["k1"] - 1e-4) < 3 * camera["std"]["k1"]


def test_the_generator_writes_the_committed_files(tmp_path: Path) -> None:
    runpy.run_path(str(PROJECT / "make_project.py"))["main"](tmp_path)
    for name in ("stations.txt", "angles.txt", "truth.txt", "network.json"):
        assert (tmp_path / name).read_bytes() == (PROJECT / name).read_bytes(), name
