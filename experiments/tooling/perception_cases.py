"""Deterministic synthetic perception bench: crowd frames, per-method callables, and a timing + precision/recall table (for `qolo bench`, thesis ch. 7 methods vs ours)."""

from __future__ import annotations

import contextlib
import importlib
import logging
import time
from dataclasses import dataclass
from typing import Callable, Dict, List, Sequence

import numpy as np

from pipeline.perception.dbscan import detect_dbscan
from pipeline.perception.evaluation import DetectionEvaluator
from pipeline.perception.gmm import detect_gmm, detect_gmm_approach
from pipeline.perception.kmeans import detect_kmeans
from pipeline.perception.lof import lof_inlier_mask
from pipeline.perception.scan_points import scans_to_points
from pipeline.perception.segmentation import detect_segments
from pipeline.perception.stage import METHODS, Perception, PerceptionConfig
from experiments.tooling.synthetic_scans import CrowdFrame, SyntheticCrowd

__all__ = ["BenchCase", "make_case", "detector_callables", "stage_callables", "quality", "time_callable",
           "run_bench"]

_LOG = logging.getLogger(__name__)
DT = 0.05


@dataclass(frozen=True)
class BenchCase:
    """``frames`` of a 10-person synthetic crowd around a slowly moving robot (2 LIDARs)."""

    name: str
    n_beams: int
    frames: tuple
    points: tuple  # ScanPoints per frame (default crop)


def make_case(n_beams: int = 360, n_people: int = 10, n_frames: int = 100, seed: int = 0,
              noise_sigma_m: float = 0.01) -> BenchCase:
    crowd = SyntheticCrowd(n_people, seed=seed, half_size_m=3.5, speed_mps=1.0, robot_velocity=(0.3, 0.0))
    frames: List[CrowdFrame] = []
    for k in range(n_frames):
        frames.append(crowd.frame(k * DT, n_beams=n_beams, noise_sigma_m=noise_sigma_m))
        crowd.advance(DT)
    pts = tuple(scans_to_points(f.scans, f.robot.pose) for f in frames)
    return BenchCase(name=f"crowd{n_people}_2x{n_beams}", n_beams=n_beams, frames=tuple(frames), points=pts)


def _cycler(case: BenchCase):
    state = {"i": 0}

    def nxt():
        i = state["i"] % len(case.frames)
        state["i"] += 1
        return i

    return nxt


def detector_callables(case: BenchCase, seed: int = 0) -> Dict[str, Callable[[], object]]:
    """Zero-argument callables timing one detection function alone (points → detections);
    each call processes the next frame of the case."""
    out: Dict[str, Callable[[], object]] = {}
    nxt = _cycler(case)
    out["scan_points"] = lambda: scans_to_points(case.frames[nxt()].scans, case.frames[0].robot.pose)
    mk = lambda fn: (lambda: fn(case.points[nxt()]))  # noqa: E731
    out["segments"] = mk(detect_segments)
    out["dbscan"] = mk(lambda sp: detect_dbscan(sp.points, sp.viewpoints))
    out["kmeans"] = mk(lambda sp: detect_kmeans(sp.points, seed=seed))
    out["lof"] = mk(lambda sp: lof_inlier_mask(sp.points))
    out["gmm_cold"] = mk(lambda sp: detect_gmm(sp.points, seed=seed))
    out["gmm_lof_cold"] = mk(lambda sp: detect_gmm(sp.points[lof_inlier_mask(sp.points)], seed=seed))

    def approach(k):
        def f():
            i = nxt()
            return detect_gmm_approach(case.points[i].points, case.frames[i].people.positions, k, seed=seed)
        return f

    out["gmm_approach1"] = approach(1)
    out["gmm_approach2"] = approach(2)
    return out


def stage_callables(case: BenchCase, methods: Sequence[str] = METHODS, seed: int = 0,
                    **config) -> Dict[str, Callable[[], object]]:
    """Zero-argument callables running the whole perception stage (detector + tracker + target
    choice + enlargement) of each method on consecutive frames (time keeps increasing)."""
    out: Dict[str, Callable[[], object]] = {}
    for m in methods:
        per = Perception(PerceptionConfig(method=m, **config), seed=seed)
        state = {"k": 0}

        def f(per=per, state=state):
            k = state["k"]
            state["k"] += 1
            fr = case.frames[k % len(case.frames)]
            return per.step(fr.scans, fr.robot, fr.people, k * DT)

        out[f"stage:{m}"] = f
    return out


def quality(case: BenchCase, method: str = "segments", seed: int = 0, warmup: int = 5, **config) -> dict:
    """Precision / recall / centroid error / ID switches of the whole stage over the case."""
    per = Perception(PerceptionConfig(method=method, **config), seed=seed)
    ev = DetectionEvaluator(analysis_rad_m=per.config.analysis_rad_m)
    for k, fr in enumerate(case.frames):
        out = per.step(fr.scans, fr.robot, fr.people, k * DT)
        if k >= warmup:
            ev.update(fr.robot.pose, out.tracks, fr.gt_positions, fr.gt_ids, fr.gt_visible, out.target, None,
                      gt_velocities=fr.gt_velocities)
    return ev.summary()


@contextlib.contextmanager
def _single_thread():
    try:
        tp = importlib.import_module("threadpoolctl")  # a scikit-learn dependency
    except ImportError:  # pragma: no cover
        yield
        return
    with tp.threadpool_limits(1):
        yield


def time_callable(fn: Callable[[], object], n_calls: int = 100, warmup: int = 5) -> dict:
    for _ in range(warmup):
        fn()
    ts = np.empty(n_calls)
    for i in range(n_calls):
        t0 = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - t0
    return {"median_ms": float(np.median(ts) * 1e3), "p99_ms": float(np.percentile(ts, 99) * 1e3),
            "n": int(n_calls)}


def run_bench(beams: Sequence[int] = (360, 720), methods: Sequence[str] = METHODS, n_frames: int = 100,
              n_calls: int = 100, seed: int = 0, single_thread: bool = True) -> List[dict]:
    """Rows {case, name, median_ms, p99_ms[, precision, recall, centroid_error_m, id_switches]}.

    Stage rows carry the quality of that method measured on the same frames.  BLAS/OpenMP
    threads are limited to 1 (threadpoolctl) unless ``single_thread`` is False.
    """
    rows: List[dict] = []
    ctx = _single_thread() if single_thread else contextlib.nullcontext()
    with ctx:
        for nb in beams:
            case = make_case(nb, n_frames=n_frames, seed=seed)
            for name, fn in detector_callables(case, seed).items():
                rows.append({"case": case.name, "name": f"detect:{name}", **time_callable(fn, n_calls)})
            for name, fn in stage_callables(case, methods, seed).items():
                row = {"case": case.name, "name": name, **time_callable(fn, n_calls)}
                q = quality(case, name.split(":", 1)[1], seed)
                row.update({k: q[k] for k in ("precision", "recall", "centroid_error_m", "velocity_error_mps",
                                              "id_switches")})
                rows.append(row)
                _LOG.info("bench %s %s: %.3f ms", case.name, name, row["median_ms"])
    return rows
