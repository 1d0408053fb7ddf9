"""Missions end to end: the single-process closed loop, the paper's experiment, the launcher
of the distributed runtime and the ``formation`` command line."""
