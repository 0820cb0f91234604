"""Devices SPG talks to — cameras, chair, interlock relay — behind small protocols, with real drivers and simulators (in :mod:`spg.devices.sim`)."""
