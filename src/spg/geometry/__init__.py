"""Pure photogrammetric mathematics: no I/O, no configuration, no global state."""
