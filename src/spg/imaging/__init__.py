"""Target detection, centring and image synthesis (thesis §4.2.3, §4.3.1, §8.5); pure, no device imports."""
