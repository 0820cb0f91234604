"""SPG: stereo-photogrammetric patient positioning and monitoring for radiotherapy.

The package is layered so that data flows one way, pixels → image mm → rays → points in the
beam frame → chair command or beam permit:

* :mod:`spg.geometry` — pure photogrammetric mathematics (thesis chapter 2 and §8.4).
* :mod:`spg.imaging` — target detection, centring and image synthesis (§4.3, §8.5).
* :mod:`spg.identify` — naming targets (§8.1.4, §4.3.2).
* :mod:`spg.room`, :mod:`spg.devices`, :mod:`spg.store` — the treatment room, its devices and the
  record store, injected into the workflow.
* :mod:`spg.workflow` — calibration, system check, positioning and monitoring (chapter 8).
* :mod:`spg.cli` — the ``spg`` command.
"""

__version__ = "0.1.0"
