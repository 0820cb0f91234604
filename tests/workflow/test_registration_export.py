"""A fraction's positioning result as a DICOM Spatial Registration, read back and applied."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.dicom_registration import read_spatial_registration
from spg.geometry.iec61217 import motion_from_table_top
from spg.workflow.positioning import position_patient
from spg.workflow.references import identify_references
from spg.workflow.registration_export import (
    export_registration,
    fraction_couch_correction,
    require_dicom_frame,
)

FRAME = "1.2.826.0.1.3680043.8.498.77"


def test_round_trip_of_an_aligned_fraction(make_bench, tmp_path):
    bench = make_bench(seed=5)
    bench.check_system()
    ctx, sim = bench.ctx, bench.sim
    plan = dataclasses.replace(
        sim.plan,
        dicom={"frame-of-reference-uid": FRAME, "plan-uid": "1.2.826.0.1.3680043.8.498.78"},
    )
    ident = identify_references(ctx, plan)
    result = position_patient(ctx, plan, ident.confirm())
    assert result.aligned
    path = tmp_path / "fraction.dcm"
    uid = export_registration(result, path)

    back = read_spatial_registration(path)
    assert back.sop_instance_uid == uid and back.plan_frame_of_reference_uid == FRAME
    last = result.iterations[-1]
    # the registration applied to the plan's tumour gives where SPG measured it in the room
    tumour = back.apply(plan.tumour_scan[None])[0]
    np.testing.assert_allclose(tumour, last.tumour_beam_mm, atol=1e-6)
    # and the couch correction is every move of the run composed
    couch = fraction_couch_correction(result)
    assert back.couch_correction_deg == pytest.approx(couch.degrees(), abs=1e-6)
    moves = [it.alignment.motion.as_matrix() for it in result.iterations if it.move is not None]
    total = np.eye(4)
    for m in moves:
        total = m @ total
    np.testing.assert_allclose(motion_from_table_top(couch), total, atol=1e-9)
    # the first determination moved by the couch correction lands on the last (up to the
    # chair's own error, which positioning iterated away)
    first = result.iterations[0]
    moved = total[:3, :3] @ first.tumour_beam_mm + total[:3, 3]
    assert np.linalg.norm(moved - last.tumour_beam_mm) < 2.0


def test_a_hand_written_plan_has_no_frame_of_reference(make_bench):
    bench = make_bench(seed=5)
    with pytest.raises(InputError, match="no DICOM frame of reference"):
        require_dicom_frame(bench.sim.plan)


def test_cli_refuses_a_registration_for_a_hand_written_plan_before_anything_moves(tmp_path, capsys):
    from spg.cli import main
    from spg.formats.plan import write_plan
    from spg.room.head import make_plan, standard_head

    plan = tmp_path / "plan.txt"
    write_plan(plan, make_plan(standard_head(), np.random.default_rng(1)))
    db = tmp_path / "records.sqlite"
    argv = ["position", "--plan", str(plan), "--yes", "--db", str(db)]
    code = main([*argv, "--registration", str(tmp_path / "r.dcm")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("spg: error: ") and "spg plan import" in err
    assert not db.exists() and not (tmp_path / "r.dcm").exists()
