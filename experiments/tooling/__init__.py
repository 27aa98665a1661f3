"""Offline tooling for the pipeline stages (not code that runs on the robot).

``*_cases``: the deterministic bench cases of each stage (``qolo bench``); ``*_figures``: the
thesis-style plots (matplotlib, imported lazily); ``synthetic_scans``: analytic ray–circle LIDAR
scans of a walking crowd (perception tests and bench inputs).
"""
