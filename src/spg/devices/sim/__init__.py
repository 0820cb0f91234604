"""Simulators that speak the same protocols as the real devices (cameras, chair, relay)."""
