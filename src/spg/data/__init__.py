"""Package data: the control frame of the 1991 development (``control_frame_40.txt``) and
other reference files, read through :mod:`importlib.resources`.
"""
