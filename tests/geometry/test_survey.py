"""Control-frame survey from theodolite angles by fictitious images (§6.2)."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.points import parse_points
from spg.geometry.survey import (
    ARCSEC,
    FICTITIOUS_PRINCIPAL_DISTANCE,
    Station,
    TheodoliteObservations,
    VerticalAngle,
    adjust_survey,
    fictitious_images,
    instrument_directions,
)
from spg.geometry.survey_synth import ring_of_stations, simulate_survey


def _frame():
    text = (resources.files("spg.data") / "control_frame_40.txt").read_text()
    table = parse_points(text, 3, "control_frame_40.txt")
    ids = [int(i) for i in table.ids]
    # Targets 1-10 front (+Z), 11-20 left (−X), 21-30 back (−Z), 31-40 right (+X).
    normals = np.array(
        [[0, 0, 1] if i <= 10 else [-1, 0, 0] if i <= 20 else [0, 0, -1] if i <= 30 else [1, 0, 0]
         for i in ids], dtype=float,
    )  # fmt: skip
    return table.ids, table.values, normals


def _stations(X):
    return ring_of_stations(
        X.mean(axis=0), 3000.0, 6, [1300, 1500, 1400, 1600, 1350, 1450], start=math.radians(30)
    )


def test_one_arcsecond_is_about_one_micrometre():
    assert FICTITIOUS_PRINCIPAL_DISTANCE * ARCSEC == pytest.approx(1e-3, rel=1e-5)


def test_instrument_directions_convention():
    d = instrument_directions(np.radians([0.0, 90.0, 0.0]), np.radians([90.0, 90.0, 0.0]))
    np.testing.assert_allclose(d, [[1, 0, 0], [0, 0, 1], [0, 1, 0]], atol=1e-15)


def test_forty_target_frame_from_six_stations():
    """1-3″ noise, readings rounded to 1″: target σ near 0.1 mm, agreeing with the truth."""
    names, X, normals = _frame()
    stations = _stations(X)
    obs = simulate_survey(names, X, stations, np.random.default_rng(0), normals=normals)
    res = adjust_survey(stations, obs)
    assert res.bundle.converged
    assert len(res.targets) == 40
    truth = X[[names.index(t) for t in res.targets]]
    err = res.xyz - truth
    assert 0.05 < float(np.mean(res.std)) < 0.2
    assert float(np.max(res.std)) < 0.3
    assert float(np.sqrt(np.mean(err**2))) < 0.15
    assert np.all(np.abs(err) < 4.0 * res.std)
    assert 1.0 < res.sigma0_arcsec < 3.0
    # The back-sights between pillars oriented the circles but lie far off the image axes.
    assert len(res.orientation_only) == 6
    # Perspective centres stayed fixed, rotations were adjusted (thesis §6.2 (iii)).
    for st, im in zip(stations, res.bundle.images, strict=True):
        np.testing.assert_allclose(im.exterior.centre, st.position)
        assert im.std["Xc"] == 0.0 and im.std["omega"] > 0.0


def test_noise_free_survey_is_exact():
    names, X, normals = _frame()
    stations = _stations(X)
    obs = simulate_survey(
        names, X, stations, np.random.default_rng(1), normals=normals,
        noise_arcsec=(0.0, 0.0), resolution_arcsec=0.0,
    )  # fmt: skip
    res = adjust_survey(stations, obs)
    truth = X[[names.index(t) for t in res.targets]]
    np.testing.assert_allclose(res.xyz, truth, atol=1e-7)


def test_elevation_angles_and_control_targets_orient_a_station():
    names, X, _ = _frame()
    stations = [Station("A", [2000.0, 1400.0, 3500.0]), Station("B", [4200.0, 1500.0, 3400.0])]
    # Zenith angles from the truth, given as elevations; no back-sights: control targets orient.
    st, tg, hz, el = [], [], [], []
    rng = np.random.default_rng(2)
    for s in stations:
        zero = rng.uniform(0, 2 * np.pi)
        for n, x in zip(names[:10], X[:10], strict=True):
            d = (x - s.position) / np.linalg.norm(x - s.position)
            st.append(s.name)
            tg.append(n)
            hz.append(np.mod(math.atan2(d[2], d[0]) - zero, 2 * np.pi))
            el.append(math.asin(d[1]))
    obs = TheodoliteObservations(st, tg, hz, el, VerticalAngle.ELEVATION)
    control = {names[0]: X[0], names[3]: X[3]}
    res = adjust_survey(stations, obs, control=control)
    truth = X[[names.index(t) for t in res.targets]]
    np.testing.assert_allclose(res.xyz, truth, atol=1e-6)
    assert names[0] not in res.targets


def test_a_station_without_known_sightings_is_refused():
    stations = [Station("A", [0, 0, 0]), Station("B", [1000, 0, 0])]
    obs = TheodoliteObservations(["A", "B"], ["t", "t"], [0.1, 2.0], [1.5, 1.5])
    with pytest.raises(InputError, match="station A sights no other station"):
        fictitious_images(stations, obs)


@pytest.mark.parametrize(
    ("station", "target", "vertical", "match"),
    [
        (["A"], ["A"], [1.5], "cannot observe itself"),
        (["A", "A"], ["t", "t"], [1.5, 1.5], "observed twice"),
        (["A"], ["t"], [0.0], "zenith angle"),
        (["A"], ["t"], [3.2], "zenith angle"),
    ],
)
def test_bad_observations(station, target, vertical, match):
    with pytest.raises(InputError, match=match):
        TheodoliteObservations(station, target, np.zeros(len(station)), vertical)


def test_bad_stations():
    obs = TheodoliteObservations(["Z"], ["B"], [0.0], [1.5])
    with pytest.raises(InputError, match="unknown station"):
        fictitious_images([Station("A", [0, 0, 0]), Station("B", [1, 0, 0])], obs)
    with pytest.raises(InputError, match="at least two"):
        fictitious_images([Station("A", [0, 0, 0])], obs)
    obs2 = TheodoliteObservations(["A"], ["B"], [0.0], [1.5])
    with pytest.raises(InputError, match="B has no observations"):
        fictitious_images([Station("A", [0, 0, 0]), Station("B", [1, 0, 0])], obs2)
    with pytest.raises(InputError, match="station's name"):
        fictitious_images(
            [Station("A", [0, 0, 0]), Station("B", [1, 0, 0])], obs2, control={"A": [0, 0, 0]}
        )
