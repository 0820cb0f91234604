"""``spg calibrate-room``, ``spg system-check`` and ``spg position`` across separate invocations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.formats.plan import write_plan
from spg.geometry.iec61217 import table_top_correction
from spg.geometry.motion import PatientMotion
from spg.room.head import make_plan, standard_head
from spg.store import RecordStore
from tests.store.conftest import tamper

ROOM_TOML = """
[room]
name = "test room"
{cameras}
"""
CAMERA = """
[[cameras]]
name = "cam{i}"
station = {i}
channel = {c}
model = "thesis"
seed = {i}
"""


@pytest.fixture
def room(tmp_path: Path) -> dict[str, Path]:
    config = tmp_path / "room.toml"
    cameras = "".join(CAMERA.format(i=i, c=i - 1) for i in (1, 2, 3))
    config.write_text(ROOM_TOML.format(cameras=cameras), encoding="utf-8")
    plan = tmp_path / "plan.txt"
    write_plan(plan, make_plan(standard_head(), np.random.default_rng(0), ct_noise_mm=0.1))
    return {"config": config, "db": tmp_path / "records.sqlite", "plan": plan}


def _run(capsys, room, *args: str) -> tuple[int, str, str]:
    code = main([*args, "--config", str(room["config"]), "--db", str(room["db"])])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_stages_in_order_across_invocations(room, capsys):
    code, _, err = _run(capsys, room, "system-check")
    assert code == 2
    assert "system check needs an accepted calibration of camera(s) cam1, cam2, cam3" in err

    code, out, _ = _run(capsys, room, "calibrate-room", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["ok"] and [c["accepted"] for c in data["calibration"]] == [True] * 3
    assert data["calibration_check"]["passed"]
    assert (room["db"].parent / "spg-calibrations" / "station-1.json").is_file()

    code, _, err = _run(capsys, room, "position", "--plan", str(room["plan"]))
    assert code == 2
    assert "positioning needs a passed system check for calibrations 1, 2, 3" in err

    code, out, _ = _run(capsys, room, "system-check")
    assert code == 0 and "System check passed" in out

    code, out, err = _run(capsys, room, "position", "--plan", str(room["plan"]))
    assert code == 1
    assert "not confirmed" in out and "R1" in out
    assert "identification is not confirmed" in err

    code, out, _ = _run(capsys, room, "position", "--plan", str(room["plan"]), "--yes", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["confirmed"] and data["positioning"]["outcome"] == "aligned"
    assert data["identification"]["mode"] == "automatic"
    its = data["positioning"]["iterations"]
    assert its[0]["move"] is not None and its[-1]["within_tolerance"]
    assert set(its[0]["iec61217"]) == {
        "lateral_mm",
        "longitudinal_mm",
        "vertical_mm",
        "pitch_deg",
        "roll_deg",
        "rotation_deg",
    }
    move = its[0]["move"]
    motion = PatientMotion(
        np.array(move["translation_mm"]),
        np.radians(move["alpha_deg"]),
        np.radians(move["beta_deg"]),
    )
    assert its[0]["iec61217"] == pytest.approx(table_top_correction(motion).degrees())

    code, out, _ = _run(capsys, room, "position", "--plan", str(room["plan"]), "--yes")
    assert code == 0 and "aligned" in out and "Collimator angle" in out
    assert "IEC 61217" in out

    # The simulated patient stays in place between commands (spg-sim-room.json beside the
    # records): monitoring's re-determination finds them aligned, with no new 69 mm move.
    code, out, err = _run(
        capsys, room, "monitor", "--plan", str(room["plan"]), "--yes", "--json", "--max-frames", "2"
    )
    assert "resumes where the last command left it" in err
    summary = json.loads(out)
    run = summary["positioning"]
    assert run["outcome"] == "aligned", err
    with RecordStore.open(room["db"]) as store:
        first = store.positioning(run["run_id"]).iterations[0]
        head = store.audit_head()
    assert np.linalg.norm(first.tumour_beam_mm) < 0.5
    assert first.move_translation_mm is None or np.linalg.norm(first.move_translation_mm) < 0.5
    # The summary ends with the records' audit status, verified after the run was recorded.
    assert head is not None and summary["audit"]["status"] == "verified"
    assert (summary["audit"]["head_index"], summary["audit"]["head_hash"]) == head

    assert main(["audit", "verify", "--db", str(room["db"])]) == 0
    capsys.readouterr()

    # Records altered behind SPG's back: the summary says the chain is broken, and keeps no hash.
    tamper(room["db"], "UPDATE calibrations SET sigma0_mm = 0.0001 WHERE id = 1")
    code, out, _ = _run(
        capsys, room, "monitor", "--plan", str(room["plan"]), "--yes", "--max-frames", "2"
    )
    last = out.strip().splitlines()[-1]
    assert "audit BROKEN" in last and "(no head hash to keep)" in last, out
    assert head[1] not in out and "verified" not in last


def test_operator_naming_on_the_command_line(room, capsys):
    assert _run(capsys, room, "calibrate-room")[0] == 0
    assert _run(capsys, room, "system-check")[0] == 0
    code, out, _ = _run(capsys, room, "position", "--plan", str(room["plan"]), "--json")
    assert code == 1
    ident = json.loads(out)["identification"]
    names = []
    swap = {"R1": "R5", "R5": "R1"}
    for target in ident["targets"]:
        for cam, detection in target["detections"].items():
            if detection is not None:
                names += ["--name", f"{cam}:{detection}={swap.get(target['id'], target['id'])}"]
    code, out, _ = _run(capsys, room, "position", "--plan", str(room["plan"]), "--yes", *names)
    assert code == 1
    assert "operator identification" in out and "misidentification" in out


def test_bad_arguments_exit_2_with_a_reason(room, capsys):
    code, _, err = _run(capsys, room, "calibrate-room", "--threshold", "cam1=high")
    assert code == 2 and "expected CAMERA=T" in err
    code, _, err = _run(capsys, room, "position", "--plan", str(room["plan"]), "--name", "cam1=R1")
    assert code == 2 and "CAMERA:DETECTION=ID" in err
    code, _, err = _run(capsys, room, "position", "--plan", str(room["db"].parent / "none.txt"))
    assert code == 2 and "no such file" in err
    bad = room["config"].parent / "bad.toml"
    bad.write_text("[chair]\nkind = 'sim'\nspeed = 3\n", encoding="utf-8")
    code = main(["system-check", "--config", str(bad), "--db", str(room["db"])])
    assert code == 2 and "chair.speed" in capsys.readouterr().err
