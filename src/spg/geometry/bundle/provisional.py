"""Provisional values for a bundle adjustment: space resection and intersection, alternately.

Images without an exterior orientation are resected (:func:`spg.geometry.bundle.resection.resect`)
from the points of known position they see (≥ 4); points without coordinates are intersected
(:func:`spg.geometry.intersection.intersect`) from the oriented images that see them (≥ 2).  Each
round can enable the other, so the two alternate until everything has a value or nothing more can
be done, in which case what is missing is named.

The image observations are first corrected with the cameras' provisional interior orientation
(additional parameters included, :func:`spg.geometry.bundle.model.corrected`), so that both steps
work on ideal perspective rays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.bundle.model import corrected
from spg.geometry.bundle.problem import BundleProblem
from spg.geometry.bundle.resection import resect
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.intersection import TargetStatus, intersect

__all__ = ["provisional_values"]


def _names(items: list[str], limit: int = 5) -> str:
    more = len(items) - limit
    return ", ".join(items[:limit]) + (f" and {more} more" if more > 0 else "")


def provisional_values(problem: BundleProblem) -> BundleProblem:
    """Fill in missing exterior orientations and point coordinates.

    Parameters
    ----------
    problem : BundleProblem

    Returns
    -------
    BundleProblem
        The same problem with every image oriented and every observed point coordinated (the
        given values are kept).

    Raises
    ------
    DegenerateGeometry
        When some image sees fewer than four points of known position, or some point is seen in
        fewer than two oriented images, after all rounds; the message names them.
    """
    ext = problem.exterior_rows()
    xyz = np.array(problem.points.xyz, copy=True)
    obs = problem.observations
    observed = np.zeros(len(xyz), dtype=bool)
    observed[obs.point] = True
    img_known = ~np.isnan(ext[:, 0])
    pt_known = ~np.isnan(xyz[:, 0]) | ~observed
    if img_known.all() and pt_known.all():
        return problem
    interior = problem.interior_rows()
    cam_of_image = problem.camera_index
    rows = interior[cam_of_image[obs.image]]
    reduced_ideal = corrected(obs.xy, rows, jacobian=False).u
    ideal = reduced_ideal + rows[:, 1:3]
    n_img = len(problem.images)
    while True:
        progress = False
        for j in np.flatnonzero(~img_known):
            k = np.flatnonzero((obs.image == j) & pt_known[obs.point] & observed[obs.point])
            if k.size < 4:
                continue
            c = float(interior[cam_of_image[j], 0])
            e = resect(xyz[obs.point[k]], reduced_ideal[k], c)
            ext[j] = [e.Xc, e.Yc, e.Zc, e.omega, e.kappa, e.phi]
            img_known[j] = True
            progress = True
        todo = np.flatnonzero(~pt_known)
        if todo.size and img_known.sum() >= 2:
            oriented = np.flatnonzero(img_known)
            cams = []
            for j in oriented:
                row = interior[cam_of_image[j]]
                cams.append(Camera(Interior(c=row[0], xp=row[1], yp=row[2]), Exterior(*ext[j])))
            slot = np.full(n_img, -1)
            slot[oriented] = np.arange(oriented.size)
            col = np.full(len(xyz), -1)
            col[todo] = np.arange(todo.size)
            grid = np.full((oriented.size, todo.size, 2), np.nan)
            m = (slot[obs.image] >= 0) & (col[obs.point] >= 0)
            grid[slot[obs.image[m]], col[obs.point[m]]] = ideal[m]
            if oriented.size >= 2:
                found = intersect(cams, grid)
                for t, status in enumerate(found.status):
                    if status is TargetStatus.INTERSECTED:
                        xyz[todo[t]] = found.points[t]
                        pt_known[todo[t]] = True
                        progress = True
        if not progress or (img_known.all() and pt_known.all()):
            break
    problems = []
    if not img_known.all():
        problems.append(
            "image(s) "
            + _names([problem.images[j].name for j in np.flatnonzero(~img_known)])
            + " see fewer than 4 points of known position (space resection needs 4)"
        )
    if not pt_known.all():
        problems.append(
            "point(s) "
            + _names([problem.points.names[i] for i in np.flatnonzero(~pt_known)])
            + " are seen in fewer than two oriented images (intersection needs 2)"
        )
    if problems:
        raise DegenerateGeometry("no provisional values: " + "; ".join(problems))
    images = tuple(
        im if im.exterior is not None else dataclasses.replace(im, exterior=Exterior(*ext[j]))
        for j, im in enumerate(problem.images)
    )
    xyz[~observed & np.isnan(xyz[:, 0])] = np.nan
    return problem.replace(images=images, points=problem.points.with_xyz(xyz))
