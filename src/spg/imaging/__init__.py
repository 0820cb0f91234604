"""Target detection, centring and image synthesis (thesis §4.2.3, §4.3.1, §8.5).

A pure layer: arrays in, frozen results out; it never imports devices, store or interfaces.
"""
