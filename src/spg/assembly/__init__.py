"""The composition root: build the rig, the devices and the room a ``room.toml`` describes.

The only package (with the demo, :mod:`spg.sim.demo`) that imports :mod:`spg.sim`: it chooses
between the simulators and the real drivers and hands the workflow what it needs.

* :mod:`spg.assembly.rig` — :func:`~spg.assembly.rig.open_rig`, the cameras behind the guard;
* :mod:`spg.assembly.devices` — the chair and the beam permit;
* :mod:`spg.assembly.rooms` — :func:`~spg.assembly.rooms.open_room`, the room the stages run on;
* :mod:`spg.assembly.room_files` — the survey, sensors and lenses ``room.toml`` names;
* :mod:`spg.assembly.check` — ``spg devices check`` on the configured devices.
"""
