"""Run every shipped scenario briefly and diff metrics.json between two checkouts (refactor check).

    python tools/metrics_diff.py run OUT [--duration 3] [--seeds 0]   # every scenario into OUT/
    python tools/metrics_diff.py diff A B                              # differing keys, per run

Wall-clock fields (``compute``, ``realtime_factor``, ``wall_time_s``) are ignored by the diff.
Run it under the checkout to measure (e.g. ``PYTHONPATH=/tmp/base python tools/metrics_diff.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

WALL_CLOCK = {"compute", "realtime_factor", "wall_time_s"}


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def run(out: Path, duration: float, seeds: list) -> int:
    from experiments.cli import main

    scenarios = sorted(Path("experiments/scenarios").glob("*.toml"))
    failures = 0
    for path in scenarios:
        for seed in seeds:
            rc = main(["run", str(path), "--seed", str(seed), "--out", str(out), "--quiet",
                       "--no-rerun", "--no-video", "--set", f"duration_s={duration}"])
            print(f"{path.stem} seed {seed}: exit {rc}", flush=True)
            failures += rc != 0
    return 1 if failures else 0


def diff(a: Path, b: Path) -> int:
    runs_a = {p.relative_to(a).parent for p in a.rglob("metrics.json")}
    runs_b = {p.relative_to(b).parent for p in b.rglob("metrics.json")}
    n_diff = 0
    for run_dir in sorted(runs_a | runs_b):
        if run_dir not in runs_a or run_dir not in runs_b:
            print(f"{run_dir}: only in {'A' if run_dir in runs_a else 'B'}")
            n_diff += 1
            continue
        ma = json.loads((a / run_dir / "metrics.json").read_text())
        mb = json.loads((b / run_dir / "metrics.json").read_text())
        for key in WALL_CLOCK:
            ma.pop(key, None)
            mb.pop(key, None)
        fa, fb = _flatten(ma), _flatten(mb)
        keys = sorted(k for k in set(fa) | set(fb) if not _same(fa.get(k), fb.get(k)))
        if keys:
            n_diff += 1
            print(f"{run_dir}: {len(keys)} keys differ")
            for k in keys:
                print(f"    {k}: {fa.get(k, '<absent>')!r} -> {fb.get(k, '<absent>')!r}")
    print(f"{len(runs_a | runs_b)} runs compared, {n_diff} differ")
    return 1 if n_diff else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--duration", type=float, default=3.0)
    r.add_argument("--seeds", type=int, nargs="+", default=[0])
    d = sub.add_parser("diff")
    d.add_argument("a")
    d.add_argument("b")
    args = p.parse_args()
    if args.cmd == "run":
        return run(Path(args.out), args.duration, args.seeds)
    return diff(Path(args.a), Path(args.b))


if __name__ == "__main__":
    sys.exit(main())
