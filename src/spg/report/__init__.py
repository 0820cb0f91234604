"""Reports of the records: thesis-style text (calibration, checks, transformation, monitoring)
and PNG plots (residual vectors per camera, the monitoring trace), and the printable HTML
treatment report of one fraction.

Every function takes the stored records (:mod:`spg.store.records`) or a monitoring trace and
returns text or writes a file; none reads configuration or talks to a device.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from spg._lazy import lazy_attributes

if TYPE_CHECKING:
    from spg.report.calibration import (
        calibration_check_report,
        calibration_report,
        system_check_report,
    )
    from spg.report.monitoring import monitoring_report
    from spg.report.plots import monitoring_plot, residual_plot
    from spg.report.transformation import transformation_report
    from spg.report.treatment import fraction_report_html, fraction_report_pdf

__all__ = [
    "calibration_check_report",
    "calibration_report",
    "fraction_report_html",
    "fraction_report_pdf",
    "monitoring_plot",
    "monitoring_report",
    "residual_plot",
    "system_check_report",
    "transformation_report",
]

# Imported on first use (PEP 562), so that importing one submodule does not load the
# others' libraries (matplotlib, Jinja, the record store): see docs/BENCHMARKS.md, "Start-up".
_LAZY: dict[str, str] = {
    "calibration_check_report": "spg.report.calibration",
    "calibration_report": "spg.report.calibration",
    "system_check_report": "spg.report.calibration",
    "monitoring_report": "spg.report.monitoring",
    "monitoring_plot": "spg.report.plots",
    "residual_plot": "spg.report.plots",
    "transformation_report": "spg.report.transformation",
    "fraction_report_html": "spg.report.treatment",
    "fraction_report_pdf": "spg.report.treatment",
}


__getattr__, __dir__ = lazy_attributes(__name__, globals(), _LAZY, __all__)
