"""Everything simulated: the room, the patient's motion, the truth, the camera, chair and relay
simulators (behind the same protocols as the real drivers) with their pty/TCP servers, and the
demo scenario.  Only the demo and the room factory import this package.
"""
