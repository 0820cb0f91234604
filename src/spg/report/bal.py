"""A BAL adjustment's outcome as the ``spg bundle --bal --json`` object and as a text report.

Costs are ``½·Σ r²`` in pixels² (SciPy's ``least_squares`` definition), the RMS reprojection error
in pixels; BAL problems carry no world unit, so no length is reported.
"""

from __future__ import annotations

from typing import Any

from spg.geometry.bundle.bal_adjust import BALResult

__all__ = ["bal_report", "bal_to_json"]


def bal_to_json(result: BALResult, seconds: float, source: str) -> dict[str, Any]:
    """The ``spg bundle --bal FILE --json`` object."""
    p = result.problem
    return {
        "file": source,
        "cameras": p.n_cameras,
        "points": p.n_points,
        "observations": len(p.camera_index),
        "initial_cost": result.initial_cost,
        "final_cost": result.final_cost,
        "rms_px": result.rms,
        "iterations": result.iterations,
        "converged": result.converged,
        "reason": result.reason,
        "seconds": seconds,
        "cost_history": list(result.cost_history),
    }


def bal_report(result: BALResult, seconds: float, source: str) -> str:
    """The text report of ``spg bundle --bal FILE``."""
    p = result.problem
    lines = [
        f"BUNDLE ADJUSTMENT (BAL) {source}",
        f"cameras {p.n_cameras}, points {p.n_points}, observations {len(p.camera_index)}",
        "camera model: P = R(w)·X + t, p = -P/Pz, pixel = f·(1 + k1·|p|² + k2·|p|⁴)·p",
        "datum: none (Levenberg-Marquardt damping keeps the normal equations regular)",
        f"initial cost (½Σr²)   {result.initial_cost:.6e} px²",
        f"final cost (½Σr²)     {result.final_cost:.6e} px²",
        f"RMS reprojection      {result.rms:.4f} px",
        f"iterations            {result.iterations}",
        f"time                  {seconds:.2f} s",
        f"{'converged' if result.converged else 'NOT converged'}: {result.reason}",
    ]
    return "\n".join(lines) + "\n"
