"""Naming targets: by predicted image positions (§8.1.4), by geometric correspondence between the
cameras (§4.3.2) and by the pattern of inter-target distances of the plan (beyond §8.4.1).

Pure: imports only :mod:`spg.geometry`, NumPy and SciPy.
"""
