"""Sweep backends: a local process pool ("spawn" context) or Ray, both running ``execute_cell``.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Dict, List, Optional

from experiments.io import replace_dir
from experiments.schema import (
    ScenarioError,
)
from experiments.sweep_cells import (
    cell_done,
    clean_stale,
    execute_cell,
    read_cell_json,
    write_json,
)
from experiments.sweep_spec import Cell, canonical

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- backends
def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def progress_bar(total: int, initial: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="cell", disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


def run_local(todo: List[Dict[str, Any]], cells_dir: Path, workers: int, bar,
               max_pool_restarts: int = 20) -> List[Dict[str, Any]]:
    """Run ``todo`` on a "spawn" process pool (in-process with ``workers = 0``).

    At most ``2 · workers`` cells are submitted at a time: a Ctrl-C then has a handful of
    futures to cancel, not the whole sweep, and stops the pool at once (:func:`_interrupted`).
    """
    import multiprocessing

    results: List[Dict[str, Any]] = []
    if workers == 0:
        for c in todo:
            results.append(execute_cell(c, str(cells_dir), "inline"))
            bar.update(1)
        return results
    ctx = multiprocessing.get_context("spawn")
    pending: Dict[str, Dict[str, Any]] = {c["id"]: c for c in todo}  # in order (dicts keep it)
    restarts = 0
    suspects: set = set()
    while pending:
        # Cells in flight when a worker died run alone first, each in its own one-worker pool:
        # if that pool breaks too, the cell killed its worker and is recorded as failed.
        for c in [pending[i] for i in list(suspects) if i in pending]:
            ex = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init,
                                     initargs=(os.getpid(),))
            try:
                meta = ex.submit(execute_cell, c, str(cells_dir), "local").result()
            except BrokenProcessPool:
                clean_stale(cells_dir)
                meta = _record_crash(c, cells_dir)
            except BaseException:
                _interrupted(ex)
                raise
            ex.shutdown(wait=True)
            results.append(meta)
            del pending[c["id"]]
            suspects.discard(c["id"])
            bar.update(1)
        if not pending:
            break
        ex = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                 initializer=_worker_init, initargs=(os.getpid(),))
        queue = iter(list(pending.values()))
        futs: Dict[Any, Dict[str, Any]] = {}
        broken = False
        try:
            while True:
                while not broken and len(futs) < 2 * workers:
                    c = next(queue, None)
                    if c is None:
                        break
                    futs[ex.submit(execute_cell, c, str(cells_dir), "local")] = c
                if not futs:
                    break
                done, _ = wait(futs, return_when=FIRST_COMPLETED)
                for f in done:
                    c = futs.pop(f)
                    try:
                        results.append(f.result())
                        del pending[c["id"]]
                        bar.update(1)
                    except BrokenProcessPool:
                        broken = True
                    except Exception as exc:  # noqa: BLE001 - e.g. unpicklable result
                        log.warning("cell %s: worker error %s", c["dir"], exc)
                        results.append({**c, "status": "failed", "error": f"worker: {exc}"})
                        del pending[c["id"]]
                        bar.update(1)
                if broken and not futs:
                    break
        except BaseException:  # Ctrl-C: stop now; finished cells are already on disk
            _interrupted(ex)
            raise
        ex.shutdown(wait=True, cancel_futures=True)
        if broken:
            restarts += 1
            # A worker died (killed, segfault, OOM).  Finished cells are on disk; the cells that
            # were in flight left a .tmp-<id>-* dir: they become suspects, the others are retried.
            pending = {i: c for i, c in pending.items() if not cell_done(cells_dir, _cell_from_desc(c))}
            suspects |= {i for i in pending if any(cells_dir.glob(f".tmp-{i}-*"))}
            clean_stale(cells_dir)
            if restarts > max_pool_restarts:
                log.error("process pool broke %d times; %d cells left for the next run",
                          restarts, len(pending))
                break
            if pending:
                log.warning("a worker process died; %d cells left (%d run alone first)",
                            len(pending), len(suspects))
    return results


def _interrupted(ex: ProcessPoolExecutor) -> None:
    """Stop the pool after a Ctrl-C (or any error of the driver), with SIGINT ignored meanwhile:
    a second Ctrl-C does not abandon the clean-up halfway (the first one is re-raised after)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        _terminate_pool(ex)
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _terminate_pool(ex)
    finally:
        signal.signal(signal.SIGINT, previous)


_CRASH = ("worker process died while running this cell (alone, after dying once with it in "
          "flight): killed, crashed or out of memory")


def _record_crash(c: Dict[str, Any], cells_dir: Path, error: str = _CRASH,
                  backend: str = "local") -> Dict[str, Any]:
    """Write a failed cell whose worker process died while running it."""
    final = cells_dir / c["dir"]
    prev = read_cell_json(final) or {}
    tmp = cells_dir / f".tmp-{c['id']}-{os.getpid()}-{time.monotonic_ns()}"
    tmp.mkdir(parents=True)
    meta = {k: c[k] for k in ("id", "dir", "kind", "scenario", "params", "seed")}
    meta.update(status="failed", attempt=int(prev.get("attempt", 0)) + 1, backend=backend, error=error)
    (tmp / "traceback.txt").write_text(meta["error"] + "\n", encoding="utf-8")
    write_json(tmp / "cell.json", meta)
    replace_dir(tmp, final)
    log.warning("cell %s: %s", c["dir"], meta["error"])
    return meta


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init(parent_pid: int) -> None:
    """Workers ignore SIGINT (Ctrl-C is handled once, by the driver, which stops the pool) and
    die with the driver: a driver killed by SIGKILL leaves no worker computing cells that a
    re-run would compute again.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere a thread polls the parent's pid.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        armed = False
    if os.getppid() != parent_pid:  # the driver died before the signal was armed
        os._exit(1)
    if not armed:
        import threading

        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _terminate_pool(ex: ProcessPoolExecutor) -> None:
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # in-flight cells are abandoned (their temp dirs are removed next run)
        if p.is_alive():
            p.kill()
    for p in procs:
        p.join(timeout=5)


def _cell_from_desc(c: Dict[str, Any]) -> Cell:
    return Cell(c["kind"], c["scenario"], canonical(c["params"]), c["seed"], c["id"], c["dir"], c["payload"])


def run_ray(todo: List[Dict[str, Any]], cells_dir: Path, address: Optional[str], workers: int,
             bar) -> List[Dict[str, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise ScenarioError("--backend ray: ray is not installed (pip install 'qolo-testbed[ray]')") from exc
    started = False
    if not ray.is_initialized():
        root = str(Path(__file__).resolve().parents[1])
        runtime_env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                                    "PYTHONPATH": os.pathsep.join(
                                        [root, os.getcwd()] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}}
        if address:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
        else:
            ray.init(address="local", num_cpus=workers, include_dashboard=False, runtime_env=runtime_env,
                     log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=2)(execute_cell)
        refs = {remote.remote({**c, "prev_attempt": (read_cell_json(cells_dir / c["dir"]) or {}).get("attempt", 0)},
                              None, "ray"): c for c in todo}
        results: List[Dict[str, Any]] = []
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for r in done:
                c = refs[r]
                try:
                    meta = ray.get(r)
                    files = meta.pop("_files")
                    tmp = cells_dir / f".tmp-{c['id']}-{os.getpid()}-{time.monotonic_ns()}"
                    tmp.mkdir(parents=True)
                    for name in sorted(files, key=lambda n: n == "cell.json"):  # cell.json last
                        (tmp / name).write_bytes(files[name])
                    replace_dir(tmp, cells_dir / c["dir"])
                    results.append(meta)
                except Exception as exc:  # noqa: BLE001 - the worker died (after Ray's retries)
                    results.append(_record_crash(c, cells_dir, f"ray task failed: {type(exc).__name__}: {exc}", "ray"))
                bar.update(1)
        return results
    except BaseException:
        for r in list(refs):
            try:
                ray.cancel(r, force=True)
            except Exception:  # noqa: BLE001
                pass
        raise
    finally:
        if started:
            ray.shutdown()
