"""Bench timing: what to run (``BenchConfig``), how a figure is measured (warm-up, repeats,
median / p99 / max wall-clock and thread-CPU ms, one BLAS thread) and the machine it ran on.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import os
import platform
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class BenchConfig:
    """What to run and how often.  :meth:`quick` fits in well under 2 minutes on 2 loaded cores.

    ``repeats``: timed calls per figure (stopped early once ``budget_s`` is spent and at least
    ``min_repeats`` ran); ``warmup``: untimed calls first.  ``capture_s``: seconds of the crowd
    scenario recorded as inputs.  ``control_steps``: closed-loop steps per controller (the first
    ``warmup`` are not counted).  ``closed_loop_s``: simulated seconds of the real-time-factor run.
    ``startup_repeats``: fresh interpreters per side of ``cli.startup.ratio``.
    """

    quick: bool = False
    repeats: int = 400
    min_repeats: int = 30
    warmup: int = 10
    budget_s: float = 4.0
    seed: int = 0
    scenario: str = "demo_crowd_follow"
    n_people: int = 10
    crowd_people: int = 20
    capture_s: float = 10.0
    beams: Tuple[int, ...] = (360, 720)
    perception_methods: Tuple[str, ...] = ("segments", "dbscan", "kmeans", "gmm", "gmm_lof")
    detector_only: bool = True
    modulation_counts: Tuple[int, ...] = (1, 10, 20, 50)
    overlap_counts: Tuple[int, ...] = (10, 20)
    controllers: Tuple[str, ...] = ("nmpc_velocity", "nmpc_position", "bounded_mpc")
    horizons: Tuple[int, ...] = (7, 15, 20, 40)
    control_steps: int = 400
    closed_loop_s: float = 20.0
    closed_loop_thesis: bool = True
    step_gmm_lof_variant: bool = True
    render_frames: int = 60
    composite_s: float = 30.0
    single_thread: bool = True
    startup_repeats: int = 7

    @classmethod
    def full(cls) -> "BenchConfig":
        return cls()

    @classmethod
    def quick_config(cls) -> "BenchConfig":
        return cls(
            quick=True, repeats=60, min_repeats=8, warmup=3, budget_s=0.8, capture_s=3.0,
            beams=(360,), perception_methods=("segments", "kmeans", "gmm", "gmm_lof"),
            detector_only=False, modulation_counts=(1, 20), overlap_counts=(10,), horizons=(20,),
            control_steps=80, closed_loop_s=4.0, closed_loop_thesis=False, render_frames=12, composite_s=3.0,
            step_gmm_lof_variant=False, startup_repeats=3,
        )


# ---------------------------------------------------------------------------------------- timing
@contextlib.contextmanager
def blas_threads(single: bool):
    if not single:
        yield None
        return
    try:
        from threadpoolctl import threadpool_limits  # a scikit-learn dependency
    except ImportError:  # pragma: no cover
        log.warning("threadpoolctl not installed: BLAS threads not pinned")
        yield None
        return
    # threadpoolctl only limits libraries already loaded: load scikit-learn's OpenMP runtime and
    # SciPy's BLAS first, or K-means/GMM would still run 2 OpenMP threads (45 ms vs 2 ms under load)
    import scipy.linalg  # noqa: F401
    import sklearn.cluster  # noqa: F401
    import sklearn.mixture  # noqa: F401
    import sklearn.neighbors  # noqa: F401

    with threadpool_limits(limits=1) as lim:
        yield lim


def timing_stats(wall_s: Sequence[float], cpu_s: Sequence[float]) -> Dict[str, Any]:
    w = np.asarray(wall_s, float) * 1e3
    c = np.asarray(cpu_s, float) * 1e3
    return {
        "median_ms": float(np.median(w)),
        "p99_ms": float(np.percentile(w, 99)),
        "max_ms": float(np.max(w)),
        "n": int(w.size),
        "cpu_median_ms": float(np.median(c)) if c.size else None,
        "cpu_p99_ms": float(np.percentile(c, 99)) if c.size else None,
    }


def measure(fn: Callable[[], object], cfg: BenchConfig, before: Optional[Callable[[], None]] = None,
            repeats: Optional[int] = None) -> Dict[str, Any]:
    """Time ``fn()`` after ``cfg.warmup`` untimed calls; ``before()`` (untimed) runs before each call."""
    for _ in range(cfg.warmup):
        if before is not None:
            before()
        fn()
    n_max = int(repeats or cfg.repeats)
    wall, cpu = [], []
    t_end = time.perf_counter() + cfg.budget_s
    for _ in range(n_max):
        if before is not None:
            before()
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        t1 = time.perf_counter()
        cpu.append(time.thread_time() - c0)
        wall.append(t1 - t0)
        if t1 > t_end and len(wall) >= cfg.min_repeats:
            break
    return timing_stats(wall, cpu)


def result_row(ours: Dict[str, Any], base: Optional[Dict[str, Any]] = None, note: str = "",
            **extra) -> Dict[str, Any]:
    out = dict(ours)
    if base is None:
        out["baseline_median_ms"] = None
        out["baseline_p99_ms"] = None
        out["ratio"] = None
    else:
        out["baseline_median_ms"] = base["median_ms"]
        out["baseline_p99_ms"] = base["p99_ms"]
        out["ratio"] = float(base["median_ms"] / max(ours["median_ms"], 1e-12))
    if note:
        out["baseline"] = note
    out.update(extra)
    return out


# ------------------------------------------------------------------------------------ replaying
class Replay:
    """Feeds recorded frames in order to ``step(frame)``; at the end it resets (untimed) and wraps."""

    def __init__(self, frames, step: Callable[[Any], object], reset: Callable[[], None]):
        self.frames, self._step, self._reset = frames, step, reset
        self.i = 0
        self.outputs: List[Any] = []
        self.keep = False

    def before(self) -> None:
        if self.i >= len(self.frames):
            self._reset()
            self.i = 0

    def __call__(self):
        fr = self.frames[self.i]
        self.i += 1
        out = self._step(fr)
        if self.keep:
            self.outputs.append(out)
        return out


# --------------------------------------------------------------------------------- environment
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(mod: str) -> Optional[str]:
    try:
        from importlib.metadata import version

        return version(mod)
    except Exception:
        return None


def _git_commit() -> Optional[str]:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except Exception:
        return None


def environment(cfg: BenchConfig) -> Dict[str, Any]:
    """The machine and software the figures were measured on (load average at the start)."""
    try:
        import psutil

        physical = psutil.cpu_count(logical=False)
        affinity = len(psutil.Process().cpu_affinity())
    except Exception:
        physical, affinity = None, None
    pools = []
    try:
        from threadpoolctl import threadpool_info

        pools = [{"api": p.get("user_api"), "lib": p.get("internal_api"), "num_threads": p.get("num_threads")}
                 for p in threadpool_info()]
    except Exception:
        pass
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "mode": "quick" if cfg.quick else "full",
        "cpu_model": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "physical_cores": physical,
        "usable_cores": affinity,
        "load_average_start": [round(x, 2) for x in os.getloadavg()],
        "load_average_end": None,
        "single_threaded": bool(cfg.single_thread),
        "blas_threads": 1 if cfg.single_thread else None,
        "thread_pools_at_start": pools,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "mujoco": _version("mujoco"),
        "casadi": _version("casadi"),
        "scikit-learn": _version("scikit-learn"),
        "git_commit": _git_commit(),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "inputs": (f"{cfg.scenario} world recorded {cfg.capture_s:g} s, seed {cfg.seed}, "
                   f"{cfg.n_people} people; sim figures with {cfg.crowd_people} people"),
        "note": "wall-clock on a shared machine: figures are noisy (see the load averages)",
    }
