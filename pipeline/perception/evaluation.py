"""Detection and tracking evaluation against ground truth: precision, recall, centroid error, ID switches, target-lost frames."""

from __future__ import annotations

from typing import Dict, Optional

import numpy as np

from pipeline.types import Obstacles, Target

__all__ = ["DetectionEvaluator"]


class DetectionEvaluator:
    """Accumulates per-frame matching of tracks to ground-truth pedestrians.

    Each frame, tracks and ground-truth pedestrians are matched one-to-one (Hungarian on the
    centre distance, pairs farther than ``match_radius_m`` unmatched).  Only pedestrians within
    ``analysis_rad_m`` of the robot and visible (``gt_visible``, if given) count for recall;
    only tracks within ``analysis_rad_m`` count for precision, and they may match any
    pedestrian (an occluded person a track coasts on is not a false positive).  An ID switch is
    counted when a pedestrian is matched to a different track id than the last time it was
    matched (CLEAR-MOT style).  A target-lost frame is a frame with a ground-truth target where
    the estimate is missing, never acquired, or farther than ``match_radius_m`` from it.

    The runner passes the raw tracks *including* the target (``PerceptionOutput.tracks``);
    if it passes obstacles with the target excluded, the target estimate is added back.
    """

    def __init__(self, match_radius_m: float = 0.5, analysis_rad_m: float = 3.0):
        self.match_radius_m = float(match_radius_m)
        self.analysis_rad_m = float(analysis_rad_m)
        self.reset()

    def reset(self) -> None:
        self.frames = 0
        self.tp_tracks = 0
        self.n_tracks = 0
        self.tp_gt = 0
        self.n_gt = 0
        self.err_sum = 0.0
        self.err_n = 0
        self.vel_err_sum = 0.0
        self.vel_err_n = 0
        self.id_switches = 0
        self.target_frames = 0
        self.target_lost_frames = 0
        self.target_err_sum = 0.0
        self.target_err_n = 0
        self._last_track_of: Dict[int, int] = {}

    def update(
        self,
        robot_pose,
        tracks: Obstacles,
        gt_positions,
        gt_ids,
        gt_visible=None,
        target_estimate: Optional[Target] = None,
        gt_target_id: Optional[int] = None,
        gt_velocities=None,
    ) -> None:
        """Add one frame.  ``gt_velocities[P,2]`` (optional) adds the velocity error of matches."""
        self.frames += 1
        rp = np.asarray(robot_pose, float).reshape(-1)[:2]
        gt = np.asarray(gt_positions, float).reshape(-1, 2)
        gid = np.asarray(gt_ids, np.int64).reshape(-1)
        okg = np.isfinite(gt).all(axis=1)
        vis = (
            np.ones(gt.shape[0], bool)
            if gt_visible is None
            else np.asarray(gt_visible, bool).reshape(-1)
        )
        tc = tracks.center if tracks is not None else np.zeros((0, 2))
        tid = tracks.track_id if tracks is not None else np.zeros(0, np.int64)
        if (
            target_estimate is not None
            and target_estimate.acquired
            and target_estimate.visible
            and target_estimate.track_id not in set(tid.tolist())
        ):
            tc = np.concatenate([tc, target_estimate.position[None]])
            tid = np.concatenate([tid, [target_estimate.track_id]])
        okt = np.isfinite(tc).all(axis=1)
        tc, tid = tc[okt], tid[okt]
        gv = None if gt_velocities is None else np.asarray(gt_velocities, float).reshape(-1, 2)[okg]
        tv = tracks.velocity if tracks is not None else np.zeros((0, 2))
        if tv.shape[0] < tc.shape[0] and target_estimate is not None:  # appended above
            tv = np.concatenate([tv, target_estimate.velocity[None]])
        tv = tv[okt]
        gt, gid, vis = gt[okg], gid[okg], vis[okg]
        if not np.isfinite(rp).all():
            rp = np.zeros(2)
        in_t = np.hypot(tc[:, 0] - rp[0], tc[:, 1] - rp[1]) <= self.analysis_rad_m
        relevant = vis & (np.hypot(gt[:, 0] - rp[0], gt[:, 1] - rp[1]) <= self.analysis_rad_m)
        rows = cols = np.zeros(0, np.int64)
        d = np.zeros((0, 0))  # no matches without tracks and ground truth
        if tc.shape[0] and gt.shape[0]:
            d = np.hypot(tc[:, None, 0] - gt[None, :, 0], tc[:, None, 1] - gt[None, :, 1])
            cost = np.where(d <= self.match_radius_m, d, 1e6)
            from scipy.optimize import linear_sum_assignment  # a second to import; not at load

            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] < 1e6
            rows, cols = rows[ok], cols[ok]
        matched_t = np.zeros(tc.shape[0], bool)
        matched_t[rows] = True
        matched_g = np.zeros(gt.shape[0], bool)
        matched_g[cols] = True
        self.n_tracks += int(in_t.sum())
        self.tp_tracks += int((matched_t & in_t).sum())
        self.n_gt += int(relevant.sum())
        self.tp_gt += int((matched_g & relevant).sum())
        for r, c in zip(rows, cols):
            if relevant[c]:
                self.err_sum += float(d[r, c])
                self.err_n += 1
                if gv is not None and np.isfinite(gv[c]).all():
                    self.vel_err_sum += float(np.hypot(*(tv[r] - gv[c])))
                    self.vel_err_n += 1
            g = int(gid[c])
            t = int(tid[r])
            if t >= 0:
                last = self._last_track_of.get(g)
                if last is not None and last != t:
                    self.id_switches += 1
                self._last_track_of[g] = t
        if gt_target_id is not None:
            sel = np.nonzero(gid == int(gt_target_id))[0]
            if sel.size:
                self.target_frames += 1
                gtp = gt[sel[0]]
                if target_estimate is None or not target_estimate.acquired:
                    self.target_lost_frames += 1
                else:
                    e = float(np.hypot(*(target_estimate.position - gtp)))
                    self.target_err_sum += e
                    self.target_err_n += 1
                    if not np.isfinite(e) or e > self.match_radius_m:
                        self.target_lost_frames += 1

    def summary(self) -> dict:
        return {
            "precision": self.tp_tracks / self.n_tracks if self.n_tracks else 1.0,
            "recall": self.tp_gt / self.n_gt if self.n_gt else 1.0,
            "centroid_error_m": self.err_sum / self.err_n if self.err_n else 0.0,
            "velocity_error_mps": self.vel_err_sum / self.vel_err_n if self.vel_err_n else 0.0,
            "id_switches": int(self.id_switches),
            "target_lost_frames": int(self.target_lost_frames),
            "target_frames": int(self.target_frames),
            "target_error_m": self.target_err_sum / self.target_err_n if self.target_err_n else 0.0,
            "frames": int(self.frames),
            "n_tracks": int(self.n_tracks),
            "n_gt": int(self.n_gt),
        }
