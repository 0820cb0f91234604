"""The theodolite survey's result (§6.2) as the ``spg survey --json`` object and as a report."""

from __future__ import annotations

import math
from typing import Any

from spg.formats.points import point_json
from spg.geometry.survey import SurveyResult
from spg.report.bundle import format_report

__all__ = ["survey_report", "survey_to_json"]


def survey_to_json(result: SurveyResult) -> dict[str, Any]:
    """The ``spg survey --json`` object: targets (mm), station orientations (degrees), σ̂0."""
    b = result.bundle
    targets = {n: point_json(result.xyz[k], result.std[k]) for k, n in enumerate(result.targets)}
    stations = {}
    for im in b.images:
        e = im.exterior
        stations[im.name] = {
            "omega": math.degrees(e.omega),
            "kappa": math.degrees(e.kappa),
            "phi": math.degrees(e.phi),
            "std": {a: math.degrees(im.std[a]) for a in ("omega", "kappa", "phi")},
            "observations": im.observations,
        }
    obs = b.problem.observations
    names = b.points.names
    return {
        "converged": b.converged,
        "reason": b.reason,
        "sigma0": b.sigma0,
        "sigma0_arcsec": result.sigma0_arcsec,
        "dof": b.dof,
        "iterations": b.iterations,
        "targets": targets,
        "stations": stations,
        "orientation_only": [list(p) for p in result.orientation_only],
        "residuals": [
            {
                "station": b.problem.images[obs.image[k]].name,
                "target": names[obs.point[k]],
                "vx": b.residuals[k, 0],
                "vy": b.residuals[k, 1],
            }
            for k in range(len(obs))
        ],
        "suspects": [
            {"station": s.image, "target": s.point, "coordinate": s.coordinate, "w": s.w}
            for s in b.suspects
        ],
    }


def survey_report(result: SurveyResult) -> str:
    """The text report of ``spg survey``: the bundle report of the fictitious images, σ̂0 in
    seconds of arc and the sightings used only to orient the circles.
    """
    text = format_report(result.bundle, "THEODOLITE SURVEY (fictitious images, F = 206.265 mm)")
    text += f"sigma0 = {result.sigma0_arcsec:.2f} seconds of arc\n"
    if result.orientation_only:
        pairs = ", ".join(f"{s}->{t}" for s, t in result.orientation_only)
        text += f"used only to orient the circles: {pairs}\n"
    return text
