"""The treatment workflow: calibration, system check, positioning and monitoring (thesis ch. 8)."""
