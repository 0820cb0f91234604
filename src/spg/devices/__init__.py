"""Devices SPG talks to — cameras, chair, interlock relay — behind small protocols.

Real drivers live here; simulators that speak the same protocols live in :mod:`spg.sim`, which
this package never imports.
"""
