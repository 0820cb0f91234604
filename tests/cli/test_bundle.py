"""``spg bundle`` and ``spg survey`` end to end: JSON keys, report, exit status, bad input."""

from __future__ import annotations

import json
import math
from importlib.resources import files

import numpy as np
import pytest

from spg.cli import main
from spg.formats.points import parse_points
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.synthesis import synthetic_network
from spg.geometry.survey_synth import ring_of_stations, simulate_survey

TOP_KEYS = {"converged", "sigma0", "dof", "iterations", "points", "images", "cameras"}
TOP_KEYS |= {"residuals", "suspects"}


def _project(seed=0, noise=0.001, n_points=14, n_images=4, n_control=4):
    net = synthetic_network(
        np.random.default_rng(seed), n_points=n_points, n_images=n_images, noise=noise,
        n_control=n_control,
    )  # fmt: skip
    p = net.problem
    d = {
        "units": "mm, degrees",
        "cameras": {
            "cam": {"c": -25.0, "xp": 0.0, "yp": 0.0, "fixed": ["c", "xp", "yp"],
                    "distortion": "none"}
        },
        "images": {},
        "points": {},
        "observations": [],
        "options": {"max_iterations": 50, "threshold": 1e-8, "image_std": 0.001},
    }  # fmt: skip
    for im in p.images:
        e = im.exterior
        d["images"][im.name] = {
            "camera": "cam",
            "omega": math.degrees(e.omega), "kappa": math.degrees(e.kappa),
            "phi": math.degrees(e.phi), "Xc": e.Xc, "Yc": e.Yc, "Zc": e.Zc, "fixed": [],
        }  # fmt: skip
    for i, n in enumerate(p.points.names):
        x = p.points.xyz[i]
        d["points"][n] = {
            "X": x[0], "Y": x[1], "Z": x[2],
            "fixed": ["X", "Y", "Z"] if i < n_control else [], "std": None,
        }  # fmt: skip
    o = p.observations
    for k in range(len(o)):
        d["observations"].append(
            {
                "image": p.images[o.image[k]].name,
                "point": p.points.names[o.point[k]],
                "x": float(o.xy[k, 0]),
                "y": float(o.xy[k, 1]),
            }
        )
    return d, net


def _run(capsys, tmp_path, d, *args):
    path = tmp_path / "PROJECT.json"
    path.write_text(json.dumps(d))
    code = main(["bundle", str(path), *args])
    out = capsys.readouterr()
    return code, out


def test_json_output_has_the_issue_keys(capsys, tmp_path):
    d, net = _project()
    report = tmp_path / "report.txt"
    code, out = _run(capsys, tmp_path, d, "--json", "--report", str(report))
    assert code == 0, out.err
    res = json.loads(out.out)
    assert TOP_KEYS <= set(res)
    assert res["converged"] is True
    p = res["points"]["P7"]
    assert set(p) == {"X", "Y", "Z", "sX", "sY", "sZ"}
    err = np.array([p["X"], p["Y"], p["Z"]]) - net.points[6]
    assert np.all(np.abs(err) < 4 * np.array([p["sX"], p["sY"], p["sZ"]]))
    im = res["images"]["img2"]
    assert set(im) == {"omega", "kappa", "phi", "Xc", "Yc", "Zc", "std"}
    assert set(im["std"]) == {"omega", "kappa", "phi", "Xc", "Yc", "Zc"}
    np.testing.assert_allclose(math.radians(im["omega"]), net.exterior[1, 3], atol=1e-3)
    assert set(res["residuals"][0]) == {"image", "point", "vx", "vy"}
    assert len(res["residuals"]) == len(d["observations"])
    assert res["cameras"]["cam"]["c"] == -25.0 and res["cameras"]["cam"]["std"]["c"] == 0.0
    assert res["sigma0"] == pytest.approx(0.001, rel=0.3)
    assert res["suspects"] == []
    assert set(res["correlations"]["img1"]) == {"names", "matrix"}
    text = report.read_text()
    assert "correlation matrix" in text and "OBJECT POINTS" in text and "P7" in text


def test_report_on_stdout_and_library_agreement(capsys, tmp_path):
    d, _ = _project(seed=1)
    code, out = _run(capsys, tmp_path, d)
    assert code == 0
    assert "BUNDLE ADJUSTMENT PROJECT.json" in out.out
    from spg.formats.bundle import parse_project

    problem, options = parse_project(d)
    res = adjust_bundle(problem, options)
    assert f"{res.sigma0:.6g}" in out.out


def test_blas_threads_option_is_read():
    from spg.formats.bundle import parse_project

    d = _project()[0]
    d["options"]["blas_threads"] = 2
    assert parse_project(d)[1].blas_threads == 2
    d["options"]["blas_threads"] = None
    assert parse_project(d)[1].blas_threads is None


def test_unknown_points_and_orientations_are_found(capsys, tmp_path):
    d, net = _project(seed=2, noise=0.0, n_control=6)
    for n in ("P8", "P9"):
        d["points"][n] = {}
    del d["points"]["P10"]  # observed but not listed: an unknown point
    d["images"]["img3"] = {"camera": "cam"}
    code, out = _run(capsys, tmp_path, d, "--json")
    assert code == 0, out.err
    res = json.loads(out.out)
    for n in ("P8", "P9", "P10"):
        i = int(n[1:]) - 1
        got = [res["points"][n][a] for a in "XYZ"]
        np.testing.assert_allclose(got, net.points[i], atol=1e-6)


def test_weights_on_points_and_observations(capsys, tmp_path):
    d, net = _project(seed=3, n_control=0)
    for k in range(6):
        d["points"][f"P{k + 1}"].update(zip("XYZ", net.points[k], strict=True))
        d["points"][f"P{k + 1}"]["std"] = 0.05 if k % 2 else [0.05, 0.05, None]
        if k % 2 == 0:
            d["points"][f"P{k + 1}"]["fixed"] = ["Z"]
    d["observations"][0]["std"] = [0.002, 0.002]
    d["observations"][1]["std"] = 0.002
    d["images"]["img1"]["std"] = {"Xc": 5.0, "omega": 0.5}
    code, out = _run(capsys, tmp_path, d, "--json")
    assert code == 0, out.err
    res = json.loads(out.out)
    assert 0 < res["points"]["P2"]["sX"] < 0.05
    assert res["points"]["P1"]["sZ"] == 0.0


def test_not_converged_exits_1(capsys, tmp_path):
    d, _ = _project(seed=4)
    d["options"]["max_iterations"] = 1
    d["images"]["img1"]["Xc"] += 300.0
    code, out = _run(capsys, tmp_path, d, "--json")
    assert code == 1
    assert json.loads(out.out)["converged"] is False


def test_datum_defect_is_one_line_naming_it(capsys, tmp_path):
    d, _ = _project(seed=5, n_control=0)
    code, out = _run(capsys, tmp_path, d)
    assert code == 2
    assert out.err.startswith("spg: error: ") and "datum defect" in out.err
    assert "Traceback" not in out.err


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["images"]["img1"].update(omegaa=1.0), "images.img1.omegaa: unknown key"),
        (lambda d: d["images"]["img1"].pop("phi"), "images.img1.phi: give all six"),
        (lambda d: d["images"]["img1"].update(camera="nope"), "no camera named"),
        (lambda d: d["cameras"]["cam"].update(distortion="fisheye"), "cameras.cam.distortion"),
        (lambda d: d["cameras"]["cam"].update(k1=1e-4), "cameras.cam.k1: unknown key"),
        (lambda d: d["cameras"]["cam"].pop("c"), "cameras.cam.c"),
        (lambda d: d["cameras"]["cam"].update(fixed=["q"]), "unknown parameter 'q'"),
        (lambda d: d["points"]["P5"].update(X="a"), "points.P5.X: must be a number"),
        (lambda d: d["points"]["P5"].pop("Z"), "points.P5.Z: give all three"),
        (lambda d: d["points"]["P5"].update(std=[1, 2]), "points.P5.std"),
        (lambda d: d["points"]["P1"].update(std=[0.1, None, None]), "cannot also be weighted"),
        (lambda d: d["observations"][0].pop("x"), r"observations\[0\].x: required"),
        (lambda d: d["observations"][0].update(image="zz"), "no image named"),
        (lambda d: d["observations"].append(dict(d["observations"][0])), "more than once"),
        (lambda d: d.update(units="m, gon"), "units"),
        (lambda d: d.update(extra=1), "extra: unknown key"),
        (lambda d: d["options"].update(max_iterations=0), "options.max_iterations"),
        (lambda d: d["options"].update(snooping="x"), "options.snooping"),
        (lambda d: d["options"].update(threshold=-1), "options.threshold"),
        (lambda d: d["options"].update(blas_threads=0), "options.blas_threads"),
        (lambda d: d.pop("observations"), "observations: required"),
    ],
)
def test_bad_projects_name_file_and_key(capsys, tmp_path, edit, match):
    import re

    d, _ = _project()
    edit(d)
    code, out = _run(capsys, tmp_path, d)
    assert code == 2
    assert out.err.startswith("spg: error: ") and "PROJECT.json" in out.err
    assert re.search(match, out.err), out.err


def test_missing_and_malformed_files(capsys, tmp_path):
    assert main(["bundle", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{\n  'x': 1\n}")
    assert main(["bundle", str(bad)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


# --- spg survey -------------------------------------------------------------------------------


def _survey_files(tmp_path, seed=0):
    table = parse_points(files("spg.data").joinpath("control_frame_40.txt").read_text(), 3)
    ids = [int(i) for i in table.ids]
    normals = np.array(
        [[0, 0, 1] if i <= 10 else [-1, 0, 0] if i <= 20 else [0, 0, -1] if i <= 30 else [1, 0, 0]
         for i in ids], dtype=float,
    )  # fmt: skip
    stations = ring_of_stations(
        table.values.mean(axis=0), 3000.0, 6, [1300, 1500, 1400, 1600, 1350, 1450],
        start=math.radians(30),
    )  # fmt: skip
    obs = simulate_survey(
        table.ids, table.values, stations, np.random.default_rng(seed), normals=normals
    )
    st = tmp_path / "stations.txt"
    st.write_text(
        "# name X Y Z (mm)\n"
        + "".join(f"{s.name} {s.position[0]:.3f} {s.position[1]:.3f} {s.position[2]:.3f}\n"
                  for s in stations)
    )  # fmt: skip
    ob = tmp_path / "observations.txt"
    ob.write_text(
        "# station target Hz V (degrees)\n"
        + "".join(
            f"{s} {t} {math.degrees(h):.6f} {math.degrees(v):.6f}\n"
            for s, t, h, v in zip(
                obs.station, obs.target, obs.horizontal, obs.vertical, strict=True
            )
        )
    )
    return st, ob, table


def test_survey_command_json(capsys, tmp_path):
    st, ob, table = _survey_files(tmp_path)
    report = tmp_path / "survey.txt"
    code = main(["survey", str(st), str(ob), "--json", "--report", str(report)])
    out = capsys.readouterr()
    assert code == 0, out.err
    res = json.loads(out.out)
    assert len(res["targets"]) == 40
    t = res["targets"]["12"]
    truth = table.values[table.ids.index("12")]
    np.testing.assert_allclose([t["X"], t["Y"], t["Z"]], truth, atol=0.5)
    assert 0.03 < t["sX"] < 0.3
    assert 1.0 < res["sigma0_arcsec"] < 3.0
    assert len(res["orientation_only"]) == 6
    assert set(res["stations"]["S1"]) == {"omega", "kappa", "phi", "std", "observations"}
    assert "seconds of arc" in report.read_text()


def test_survey_command_report_and_elevations(capsys, tmp_path):
    st, ob, _ = _survey_files(tmp_path, seed=1)
    lines = []
    for line in ob.read_text().splitlines():
        f = line.split()
        if f[0].startswith("#"):
            lines.append(line)
            continue
        lines.append(f"{f[0]} {f[1]} {f[2]} {90.0 - float(f[3]):.6f}")
    ob.write_text("\n".join(lines) + "\n")
    code = main(["survey", str(st), str(ob), "--vertical", "elevation"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "THEODOLITE SURVEY" in out.out and "used only to orient" in out.out


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("S1 1 10.0", "expected station, target and two angles"),
        ("S1 1 ten 90", "field 3"),
        ("S1 1 10 190", "out of range"),
        ("S1 S1 10 90", "cannot observe itself"),
        ("S1 2 10 90\nS1 2 11 90", "observed again"),
    ],
)
def test_survey_bad_observation_lines(capsys, tmp_path, line, match):
    st, _, _ = _survey_files(tmp_path)
    ob = tmp_path / "bad.txt"
    ob.write_text(line + "\n")
    assert main(["survey", str(st), str(ob)]) == 2
    err = capsys.readouterr().err
    assert match in err and "bad.txt, line" in err


def test_survey_bad_option_and_empty_file(capsys, tmp_path):
    st, ob, _ = _survey_files(tmp_path)
    assert main(["survey", str(st), str(ob), "--max-off-axis", "95"]) == 2
    assert "--max-off-axis" in capsys.readouterr().err
    empty = tmp_path / "empty.txt"
    empty.write_text("# nothing\n")
    assert main(["survey", str(st), str(empty)]) == 2
    assert "no observations" in capsys.readouterr().err


def test_survey_with_control_targets(capsys, tmp_path):
    st, ob, table = _survey_files(tmp_path, seed=2)
    ctrl = tmp_path / "control.txt"
    ids = ["1", "12", "23", "34"]
    ctrl.write_text(
        "".join(
            f"{i} " + " ".join(f"{v:.3f}" for v in table.values[table.ids.index(i)]) + "\n"
            for i in ids
        )
    )
    code = main(["survey", str(st), str(ob), "--control", str(ctrl), "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    res = json.loads(out.out)
    assert len(res["targets"]) == 36 and "12" not in res["targets"]


def _bal_file(tmp_path, seed=3):
    from spg.formats.bal import write_bal
    from spg.geometry.bundle.synthesis import synthetic_bal

    net = synthetic_bal(np.random.default_rng(seed), n_cameras=5, n_points=40, noise=0.3)
    path = tmp_path / "problem.txt"
    write_bal(path, net.problem)
    return path


def test_bal_json_report_and_out_file(capsys, tmp_path):
    from spg.formats.bal import read_bal
    from spg.geometry.bundle.bal_adjust import bal_cost

    path = _bal_file(tmp_path)
    out = tmp_path / "adjusted.txt"
    code = main(["bundle", "--bal", str(path), "--json", "--out", str(out)])
    res = json.loads(capsys.readouterr().out)
    assert code == 0
    assert res["converged"] is True
    assert {"initial_cost", "final_cost", "rms_px", "iterations", "seconds"} <= set(res)
    assert (res["cameras"], res["points"]) == (5, 40)
    assert res["final_cost"] < res["initial_cost"]
    adjusted = read_bal(out)
    assert bal_cost(adjusted) == pytest.approx(res["final_cost"], rel=1e-12)
    assert res["rms_px"] == pytest.approx(math.sqrt(res["final_cost"] / res["observations"]))
    code = main(["bundle", "--bal", str(path), "--report", str(tmp_path / "r.txt")])
    text = capsys.readouterr().out
    assert code == 0 and "final cost" in text and "RMS reprojection" in text
    assert (tmp_path / "r.txt").read_text() == text


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ([], "give either PROJECT.json or --bal FILE"),
        (["PROJECT.json", "--bal", "x.txt"], "give either PROJECT.json or --bal FILE"),
        (["PROJECT.json", "--out", "x.txt"], "--out writes a BAL problem: it needs --bal"),
        (["--bal", "missing.txt"], "missing.txt: no such file"),
    ],
)
def test_bal_usage_errors_are_one_line(capsys, tmp_path, monkeypatch, args, match):
    monkeypatch.chdir(tmp_path)
    code = main(["bundle", *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("spg: error: ") and match in err and err.count("\n") == 1


def test_a_bad_bal_file_names_the_line(capsys, tmp_path):
    path = _bal_file(tmp_path)
    lines = path.read_text().splitlines()
    lines[3] = "0 99 1.0 2.0"
    path.write_text("\n".join(lines) + "\n")
    code = main(["bundle", "--bal", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "problem.txt, line 4: field 2: point index 99 is outside 0 … 39" in err
