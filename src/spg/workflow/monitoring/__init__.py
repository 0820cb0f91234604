"""Monitoring at video rate (§8.5): the entry points, the frame loop, its set-up, log and types."""
