"""Replay of recorded pedestrian trajectories (ETH / UCY, Social-GAN text format).

File format (``sim/crowd/data/README.md``): tab-separated ``frame  id  x  y`` rows, one row
per person every 10 frames; 10 frames = 0.4 s, except ``eth`` where 0.667 s (10/15 s) gives
physical speeds (the Social-GAN resampling caveat).  ``dt_row_s=None`` picks this automatically.

Time: simulation time t plays data time τ = t + ``time_offset_s``, τ = 0 at the file's first frame.
Positions are interpolated linearly between a person's consecutive rows; outside a person's
lifetime (before the first row, after the last, or in an annotation gap longer than 1.5 rows) the
slot's row is NaN (absent).  ``crop`` (dataset coordinates) drops rows outside the box, so a person
is present only while inside it; ``origin_shift`` is then added to every position.

Bodies: the tracks (one per contiguous run of a person's rows) are assigned to a fixed pool of
slots by interval colouring (sorted by start, each to a slot whose previous track ended strictly
earlier), which is optimal: the slot count equals the maximum number of simultaneous tracks.
``max_pedestrians`` caps the pool; tracks that do not fit are dropped (``n_dropped``).

``replace_pedestrian=id``: that person is not replayed; ``replaced_trajectory()`` gives their
whole path (sim time, shifted, not cropped) so the world can start the robot there and use the
final position as its goal.
"""

from __future__ import annotations

import heapq
import logging
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from sim.pedestrians import CrowdContext

__all__ = [
    "DATA_DIR",
    "ReplayMotion",
    "available_datasets",
    "dataset_path",
    "default_row_period_s",
    "load_trajectories",
]

_LOG = logging.getLogger(__name__)
_FRAMES_PER_ROW = 10.0
_TOL_S = 1e-6


# The ETH/UCY files ship inside the package (``sim/crowd/data/README.md``: source, licence, checksums).
DATA_DIR = Path(__file__).resolve().parent / "data"


def available_datasets(data_dir: Optional[Path] = None) -> Tuple[str, ...]:
    """The dataset names (file stems) a replay crowd can use, sorted."""
    folder = Path(data_dir) if data_dir is not None else DATA_DIR
    return tuple(sorted(p.stem for p in folder.glob("*.txt"))) if folder.is_dir() else ()


def dataset_path(name: str, data_dir: Optional[Path] = None) -> Path:
    """The file of dataset ``name``; ``ValueError`` unless it is one of :func:`available_datasets`.

    Only a bare name is accepted, never a path, so a scenario cannot read outside the data folder.
    """
    folder = Path(data_dir) if data_dir is not None else DATA_DIR
    names = available_datasets(folder)
    if name not in names:
        raise ValueError(
            f"replay dataset file {name}.txt not found in {folder}; expected one of: "
            f"{', '.join(names) or 'none available'}"
        )
    return folder / f"{name}.txt"


def default_row_period_s(dataset_path: Path) -> float:
    """0.4 s per 10-frame row, 10/15 s for ETH "univ" (``eth.txt``), see the data README."""
    stem = Path(dataset_path).stem.lower()
    return 10.0 / 15.0 if stem in ("eth", "biwi_eth") else 0.4


def load_trajectories(dataset_path: Path) -> np.ndarray:
    """The raw (N, 4) array frame, id, x, y; raises ``ValueError`` for a malformed file."""
    path = Path(dataset_path)
    if not path.is_file():
        raise FileNotFoundError(f"replay dataset not found: {path}")
    a = np.loadtxt(path, ndmin=2)
    if a.ndim != 2 or a.shape[1] != 4 or a.shape[0] == 0:
        raise ValueError(f"{path}: expected rows of 4 columns (frame, id, x, y), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{path}: non-finite values")
    return a


class ReplayMotion:
    """Replayed pedestrians (MotionModel); one slot per simultaneously present person."""

    def __init__(
        self,
        indices: Optional[Sequence[int]],
        dataset_path: Path,
        dt_row_s: Optional[float] = None,
        time_offset_s: float = 0.0,
        crop: Optional[Tuple[float, float, float, float]] = None,
        origin_shift: Tuple[float, float] = (0.0, 0.0),
        replace_pedestrian: Optional[int] = None,
        max_pedestrians: Optional[int] = None,
    ) -> None:
        self.dataset_path = Path(dataset_path)
        self.dt_row_s = (
            default_row_period_s(self.dataset_path) if dt_row_s is None else float(dt_row_s)
        )
        if not self.dt_row_s > 0:
            raise ValueError(f"ReplayMotion.dt_row_s must be > 0, got {dt_row_s}")
        self.time_offset_s = float(time_offset_s)
        self.origin_shift = np.asarray(origin_shift, dtype=float).reshape(2)
        self.replace_pedestrian = replace_pedestrian
        a = load_trajectories(self.dataset_path)
        frame0 = a[:, 0].min()
        t = (a[:, 0] - frame0) / _FRAMES_PER_ROW * self.dt_row_s
        ids = np.rint(a[:, 1]).astype(np.int64)
        xy = a[:, 2:4]
        order = np.lexsort((t, ids))
        t, ids, xy = t[order], ids[order], xy[order]
        self.data_end_s = float(t.max())

        if replace_pedestrian is not None:
            sel = ids == int(replace_pedestrian)
            if not np.any(sel):
                raise ValueError(
                    f"replace_pedestrian: id {replace_pedestrian} not in {self.dataset_path.name}"
                )
            self._replaced: Optional[Tuple[np.ndarray, np.ndarray]] = (
                t[sel] - self.time_offset_s,
                xy[sel] + self.origin_shift,
            )
            keep = ~sel
            t, ids, xy = t[keep], ids[keep], xy[keep]
        else:
            self._replaced = None

        if crop is not None:
            xmin, ymin, xmax, ymax = crop
            inside = (xy[:, 0] >= xmin) & (xy[:, 0] <= xmax)
            inside &= (xy[:, 1] >= ymin) & (xy[:, 1] <= ymax)
        else:
            inside = np.ones(t.shape[0], dtype=bool)
        # Track breaks: new person, a dropped (cropped) row, or a gap longer than 1.5 rows.
        new_person = np.r_[True, ids[1:] != ids[:-1]]
        gap = np.r_[True, np.diff(t) > 1.5 * self.dt_row_s + _TOL_S]
        crop_break = np.r_[True, ~inside[:-1]]
        brk = new_person | gap | crop_break
        t, ids, xy, brk = t[inside], ids[inside], xy[inside], brk[inside]
        track = np.cumsum(brk) - 1
        tracks: List[Tuple[float, float, int, np.ndarray]] = []
        if t.shape[0]:
            starts = np.flatnonzero(np.r_[True, track[1:] != track[:-1]])
            ends = np.r_[starts[1:], t.shape[0]]
            for s, e in zip(starts, ends):
                if e - s >= 2:  # a single row has no duration to replay
                    tracks.append((float(t[s]), float(t[e - 1]), int(ids[s]), np.arange(s, e)))
        self._assign_slots(tracks, t, ids, xy + self.origin_shift, max_pedestrians)
        n = self._times.shape[0]
        self.indices = (
            np.arange(n, dtype=np.int64)
            if indices is None
            else np.asarray(indices, dtype=np.int64).reshape(-1)
        )
        if self.indices.shape[0] != n:
            raise ValueError(
                f"ReplayMotion: {len(self.indices)} indices for {n} slots "
                f"(max simultaneous people in the replayed window)"
            )
        self._t_last = 0.0

    # -- construction ----------------------------------------------------------------------
    def _assign_slots(self, tracks, t, ids, xy, max_pedestrians) -> None:
        tracks.sort(key=lambda tr: (tr[0], tr[1]))
        free: list = []  # heap of (end time, slot)
        slots: List[list] = []
        self.n_dropped = 0
        for tr in tracks:
            start, end = tr[0], tr[1]
            if free and free[0][0] < start - _TOL_S:
                _, slot = heapq.heappop(free)
            elif max_pedestrians is None or len(slots) < max_pedestrians:
                slot = len(slots)
                slots.append([])
            else:
                self.n_dropped += 1
                continue
            slots[slot].append(tr)
            heapq.heappush(free, (end, slot))
        if self.n_dropped:
            _LOG.info(
                "replay %s: %d tracks dropped (max_pedestrians=%s)",
                self.dataset_path.name,
                self.n_dropped,
                max_pedestrians,
            )
        s = len(slots)
        m = max((sum(len(tr[3]) for tr in sl) for sl in slots), default=0)
        self._times = np.full((s, m), np.inf)
        self._xy = np.zeros((s, m, 2))
        self._track = np.full((s, m), -1, dtype=np.int64)
        self._ids = np.full((s, m), -1, dtype=np.int64)
        self._count = np.zeros(s, dtype=np.int64)
        self.slot_tracks: List[List[Tuple[int, float, float]]] = []
        k_track = 0
        for i, sl in enumerate(slots):
            rows = np.concatenate([tr[3] for tr in sl])
            k = rows.shape[0]
            self._times[i, :k] = t[rows]
            self._xy[i, :k] = xy[rows]
            self._ids[i, :k] = ids[rows]
            self._track[i, :k] = np.concatenate(
                [np.full(len(tr[3]), k_track + j) for j, tr in enumerate(sl)]
            )
            k_track += len(sl)
            self._count[i] = k
            self.slot_tracks.append(
                [(tr[2], tr[0] - self.time_offset_s, tr[1] - self.time_offset_s) for tr in sl]
            )

    # -- queries ---------------------------------------------------------------------------
    @property
    def n_slots(self) -> int:
        return int(self._times.shape[0])

    def _lookup(self, t_s: float):
        tau = float(t_s) + self.time_offset_s
        s = self.n_slots
        rows = np.arange(s)
        k = np.sum(self._times <= tau + _TOL_S, axis=1) - 1
        k0 = np.clip(k, 0, None)
        k1 = np.minimum(k0 + 1, np.maximum(self._count - 1, 0))
        valid = k >= 0
        same = valid & (k1 > k0) & (self._track[rows, k1] == self._track[rows, k0])
        t0 = self._times[rows, k0] if s else np.zeros(0)
        at_end = valid & ~same & (np.abs(tau - t0) <= _TOL_S)
        return tau, rows, k0, k1, same, at_end

    def _evaluate(self, t_s: float) -> Tuple[np.ndarray, np.ndarray]:
        tau, rows, k0, k1, same, at_end = self._lookup(t_s)
        if self.n_slots == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        t0 = self._times[rows, k0]
        t1 = np.where(same, self._times[rows, k1], t0 + 1.0)
        p0 = self._xy[rows, k0]
        p1 = self._xy[rows, k1]
        frac = np.clip((tau - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
        vel_seg = (p1 - p0) / np.maximum(t1 - t0, 1e-12)[:, None]
        pos = p0 + frac[:, None] * (p1 - p0)
        # At a track's last row: its position, with the velocity of the segment before it.
        km = np.maximum(k0 - 1, 0)
        prev_same = (k0 > 0) & (self._track[rows, km] == self._track[rows, k0])
        dtp = np.maximum(t0 - self._times[rows, km], 1e-12)
        vel_end = np.where(prev_same[:, None], (p0 - self._xy[rows, km]) / dtp[:, None], 0.0)
        present = same | at_end
        pos = np.where(same[:, None], pos, p0)
        vel = np.where(same[:, None], vel_seg, vel_end)
        pos[~present] = np.nan
        vel[~present] = np.nan
        return pos, vel

    def positions_at(self, t_s: float) -> np.ndarray:
        """Slot positions (S, 2) at simulation time ``t_s`` (NaN rows = absent)."""
        return self._evaluate(t_s)[0]

    def ground_truth_ids(self, t_s: Optional[float] = None) -> np.ndarray:
        """Dataset person id per slot at ``t_s`` (default: the last stepped time); −1 = absent."""
        t = self._t_last if t_s is None else t_s
        _, rows, k0, _, same, at_end = self._lookup(t)
        if self.n_slots == 0:
            return np.zeros(0, dtype=np.int64)
        return np.where(same | at_end, self._ids[rows, k0], -1)

    def replaced_trajectory(self) -> Tuple[np.ndarray, np.ndarray]:
        """(t_s (K,), xy (K, 2)) of the replaced person in simulation time and world frame."""
        if self._replaced is None:
            raise ValueError("ReplayMotion: no replace_pedestrian was given")
        return self._replaced[0].copy(), self._replaced[1].copy()

    @property
    def duration_s(self) -> float:
        """Simulation time at which the recording ends."""
        return self.data_end_s - self.time_offset_s

    # -- MotionModel -----------------------------------------------------------------------
    def initial_positions(self) -> np.ndarray:
        return self.positions_at(0.0)

    def reset(self, rng: np.random.Generator) -> None:
        del rng
        self._t_last = 0.0

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        self._t_last = float(ctx.t_s + ctx.dt_s)
        return self._evaluate(self._t_last)
