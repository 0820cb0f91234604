"""Validation against DBAT (Börlin & Grussenmeyer): a real self-calibration project.

PhotoModeler's image measurements of a calibration sheet (100 targets, 21 images of 2272 × 1704
pixels, σ = 0.1 px) are converted to SPG's model and adjusted; the camera parameters must agree
with DBAT's self-calibration within DBAT's reported standard deviations and σ̂0 within 1 %.

The conversion follows DBAT's "backward (photogrammetry) model 3" as its report describes it:

* pixel → image mm with one pixel size from the format height, ``s = 5.43764 mm / 1704`` (DBAT
  "uses y as the pixel size" and estimates the aspect); PhotoModeler's pixel coordinates are
  0-based pixel-centre coordinates + 0.5, i.e. measured from the image's top-left corner, which
  is also DBAT's origin: ``x = s·column``, ``y = −s·row`` (image y up, as in SPG);
* DBAT's off-unit aspect ``as`` scales the reduced x coordinate ``x − px`` before the lens
  corrections, which is SPG's affinity ``b1`` (skew ``b2`` fixed at 0, as DBAT's ``sk``; the
  agreement of px with SPG's xp to 1e-5 mm, where scaling the unreduced x would shift it by
  ``as·px`` = 1.4e-3 mm, shows the order); DBAT's principal point ``(px, py)`` is given from the
  top-left corner with y down: ``xp = px``, ``yp = −py``;
* the radial and decentring coefficients K1-K3, P1, P2 are Brown's (Eq. 2.45) in the
  corrections-added form of Eq. 2.48-2.49 in DBAT's report, i.e. SPG's k1-k3, p1, p2 (DBAT prints
  K in "mm^(-3)" etc. — the units of the radial *displacement* per mm; the coefficients multiply
  r², r⁴, r⁶);
* DBAT's camera constant is SPG's ``−c`` (SPG's c is negative, the camera looking along −z');
* object space is in metres in the project: ×1000 to mm; the four control points 1001-1004 of
  ``camcal-fixed.txt`` are fixed, the other points and all orientations free.

Nothing is copied into the project: the files are read from ``../shared`` and the test is skipped
when they are absent.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.model import AdditionalParameters
from spg.geometry.bundle.problem import (
    BundleCamera,
    BundleImage,
    BundleOptions,
    BundleProblem,
    ObservationSet,
    PointSet,
)

DBAT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "external" / "dbat_camcal"

pytestmark = pytest.mark.skipif(not DBAT.is_dir(), reason="../shared DBAT data not available")


def _sections(text: str) -> list[list[list[str]]]:
    out: list[list[list[str]]] = []
    cur: list[list[str]] = []
    for line in text.splitlines():
        fields = line.split()
        if fields:
            cur.append(fields)
        elif cur:
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return out


def convert(pm_export: Path, control: Path) -> tuple[BundleProblem, float]:
    """The PhotoModeler export as an SPG bundle problem, and σ of an image coordinate (mm)."""
    secs = _sections(pm_export.read_text())
    header = secs[0]
    height = int(header[1][3])
    c, px, py, _fw, fh, k1, k2, k3, p1, p2 = (float(v) for v in header[3])
    points = next(s for s in secs if len(s) >= 4 and all(len(r) == 7 for r in s))
    marks = next(s for s in secs if all(len(r) == 6 for r in s))
    ctrl = {}
    for line in control.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            f = line.split(",")
            ctrl[f[0]] = [1000.0 * float(v) for v in f[2:5]]
    names = [r[0] for r in points]
    xyz = np.array([[1000.0 * float(v) for v in r[1:4]] for r in points])  # provisional, mm
    fixed = np.zeros((len(names), 3), dtype=bool)
    for i, n in enumerate(names):
        if n in ctrl:
            xyz[i] = ctrl[n]
            fixed[i] = True
    s = fh / height
    index = {n: i for i, n in enumerate(names)}
    image_ids = sorted({int(r[0]) for r in marks})
    used = [r for r in marks if r[1] in index]
    xy = np.array([[float(r[2]) * s, -float(r[3]) * s] for r in used])
    sigma = float(used[0][4]) * s
    camera = BundleCamera(
        "C4040Z",
        dict(c=-c, xp=px, yp=-py, k1=k1, k2=k2, k3=k3, p1=p1, p2=p2, b1=0.0, b2=0.0),
        AdditionalParameters.BROWN,
        affinity=True,
        fixed=frozenset({"b2"}),
    )
    # No exterior orientations: SPG resects them from the provisional points.
    images = tuple(BundleImage(f"image{j}", "C4040Z") for j in image_ids)
    obs = ObservationSet(
        [image_ids.index(int(r[0])) for r in used], [index[r[1]] for r in used], xy
    )
    return BundleProblem((camera,), images, PointSet(names, xyz, fixed), obs), sigma


def dbat_report(path: Path) -> dict[str, tuple[float, float]]:
    """``{name: (value, deviation)}`` of DBAT's camera parameters, and its σ̂0."""
    text = path.read_text()
    heads = {
        "cc": "Camera Constant",
        "px": "px - principal point x",
        "py": "py - principal point y",
        "K1": "K1 - radial distortion 1",
        "K2": "K2 - radial distortion 2",
        "K3": "K3 - radial distortion 3",
        "P1": "P1 - decentering distortion 1",
        "P2": "P2 - decentering distortion 2",
        "as": "as - off-unit aspect parameter",
    }
    out = {}
    for key, head in heads.items():
        m = re.search(re.escape(head) + r":\s*\n\s*Value:\s*(\S+).*\n\s*Deviation:\s*(\S+)", text)
        assert m, head
        out[key] = (float(m.group(1)), float(m.group(2)))
    sigma0 = re.search(r"Sigma0:\s*(\S+)", text)
    redundancy = re.search(r"Redundancy\s+(\d+)", text)
    assert sigma0 and redundancy
    out["sigma0"] = (float(sigma0.group(1)), 0.0)
    out["redundancy"] = (float(redundancy.group(1)), 0.0)
    return out


@pytest.mark.parametrize(
    ("export", "report"),
    [
        ("camcal-pmexport.txt", "camcal-dbatreport.txt"),
        ("camcal-pmexport5.txt", "camcal-dbatreport5.txt"),
    ],
)
def test_self_calibration_reproduces_dbat(export, report):
    problem, sigma = convert(DBAT / export, DBAT / "camcal-fixed.txt")
    ref = dbat_report(DBAT / report)
    res = adjust_bundle(problem, BundleOptions(image_std=sigma))
    assert res.converged, res.reason
    assert res.dof == ref["redundancy"][0]
    assert res.sigma0 / sigma == pytest.approx(ref["sigma0"][0], rel=0.01)
    cam = res.cameras[0]
    v, sd = cam.values, cam.std
    ours = {
        "cc": (-v["c"], sd["c"]),
        "px": (v["xp"], sd["xp"]),
        "py": (-v["yp"], sd["yp"]),
        "K1": (v["k1"], sd["k1"]),
        "K2": (v["k2"], sd["k2"]),
        "K3": (v["k3"], sd["k3"]),
        "P1": (v["p1"], sd["p1"]),
        "P2": (v["p2"], sd["p2"]),
        "as": (v["b1"], sd["b1"]),
    }
    for key, (value, std) in ours.items():
        dbat_value, dbat_std = ref[key]
        assert abs(value - dbat_value) <= dbat_std, (key, value, dbat_value, dbat_std)
        # The precision agrees as well (DBAT prints three significant digits).
        assert std == pytest.approx(dbat_std, rel=0.02), (key, std, dbat_std)
