"""Every file format SPG reads or writes: points, calibration, bundle project, survey, plan."""
