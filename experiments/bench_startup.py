"""Bench figure of how fast a command answers: ``cli.startup.ratio``.

The CPU time (user + system, ``resource.getrusage(RUSAGE_CHILDREN)``) of a fresh
``python -m experiments.cli config <scenario>`` (load, validate and print a scenario: what every
command does before its real work, and all a bad-input error costs) divided by that of
``python -c "import numpy, mujoco"`` (the floor any simulator command pays), each the median of
``BenchConfig.startup_repeats`` runs, the two interleaved so that a change in the machine's load
hits both.  CPU time, not wall time: other processes on a shared machine do not inflate it.
Goal: <= 2 (``experiments.bench_report.GOALS``).
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict, List, Sequence

from experiments.bench_timing import BenchConfig

__all__ = ["STARTUP_FLOOR", "bench_cli_startup", "child_cpu_s"]

#: The floor: what importing the numerics and the simulator costs.
STARTUP_FLOOR = ("-c", "import numpy, mujoco")

#: The repository root: ``-m experiments.cli`` run from here measures this checkout's code.
_ROOT = Path(__file__).resolve().parents[1]


def child_cpu_s(argv: Sequence[str]) -> float:
    """CPU seconds (user + system) of one run of ``argv`` to completion; it must exit 0."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(list(argv), cwd=_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"bench: {' '.join(argv)} exited {r.returncode}: {tail}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def bench_cli_startup(cfg: BenchConfig, rates: Dict[str, Any]) -> None:
    """``cli.startup.ratio`` (and the two medians, in CPU seconds) into ``rates``."""
    floor: List[float] = []
    config: List[float] = []
    for _ in range(cfg.startup_repeats):
        floor.append(child_cpu_s([sys.executable, *STARTUP_FLOOR]))
        config.append(child_cpu_s([sys.executable, "-m", "experiments.cli", "config", cfg.scenario]))
    f, c = statistics.median(floor), statistics.median(config)
    rates["cli.startup.ratio"] = c / f
    rates["cli.startup.config_cpu_s"] = c
    rates["cli.startup.import_numpy_mujoco_cpu_s"] = f
