"""The ``qolo`` command line: run, demo, config, scenarios, figures, sweep, regress, bench, soak, view,
metrics.

Exit codes: 0 success, 2 bad input (scenario/config), an output folder another process is
writing or a link where an output belongs, 1 anything else.
"""

from __future__ import annotations

import os
import sys

# Before mujoco is imported anywhere: offscreen EGL, except for the interactive viewer (GLFW).
os.environ.setdefault("MUJOCO_GL", "glfw" if sys.argv[1:2] == ["view"] else "egl")

import argparse  # noqa: E402
import logging  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import List, Optional  # noqa: E402

from experiments.io import FolderBusyError, UnsafeOutputError  # noqa: E402
from experiments.schema import ScenarioError  # noqa: E402

log = logging.getLogger("qolo")

DEMO_SCENARIO = "demo_crowd_follow"


def _summary_lines(m: dict) -> List[str]:
    t = m.get("target", {})
    c = m.get("compute", {})
    step = c.get("step_ms", {})
    goal = m.get("goal", {})
    fmt = lambda x, f="{:.3f}": "n/a" if x is None else f.format(x)  # noqa: E731
    return [
        f"scenario           {m['scenario']} (seed {m['seed']})",
        f"simulated          {m['sim_time_s']:.1f} s in {m['wall_time_s']:.1f} s wall "
        f"({m['realtime_factor']:.1f}x real time)",
        f"success            {m['success']}",
        f"collisions         {m['collisions']} (peak contact force {m['max_contact_force_n']:.1f} N)",
        f"min clearance      {fmt(m['min_clearance_m'])} m (surface to surface)",
        f"goal               reached={goal.get('reached')} time={fmt(goal.get('time_to_goal_s'), '{:.1f}')} s",
        f"following error    mean {fmt(t.get('mean_error_m'))} m, p95 {fmt(t.get('p95_error_m'))} m, "
        f"in band {t.get('time_in_band_s', 0):.1f} s, lost frames {t.get('lost_frames', 0)}",
        f"path length        {m['motion']['path_length_m']:.2f} m, max jerk {m['motion']['max_jerk']:.2f} m/s³",
        f"pipeline step      median {step.get('median', 0):.2f} ms, p99 {step.get('p99', 0):.2f} ms, "
        f"deadline misses {c.get('deadline_misses', 0)}",
        f"solver fallbacks   {m['solver_failures']}",
    ]


def _load(args: argparse.Namespace):
    """The scenario of ``args.scenario`` with every ``--set KEY=VALUE`` applied and validated."""
    from experiments.config import load_scenario, resolve_scenario
    from experiments.schema import parse_assignment

    path = resolve_scenario(args.scenario)
    overrides = [parse_assignment(a, f"{path}: --set") for a in (getattr(args, "set", None) or ())]
    if getattr(args, "seed", None) is not None:  # --seed is the key `seed`, validated like it
        overrides.append(("seed", args.seed))
    return load_scenario(path, overrides)


def cmd_run(args: argparse.Namespace, demo: bool = False) -> int:
    scenario = _load(args)  # before the runner's imports (MuJoCo, Pillow): bad input answers at once
    from experiments.runner import run_episode, run_folder

    seed = scenario.seed
    out = run_folder(Path(args.out or "runs"), scenario)  # overrides: a folder of their own
    res = run_episode(scenario, seed=seed, out_dir=out, video=args.video, rerun=args.rerun,
                      progress=not args.quiet)
    m = res.metrics
    if not args.quiet:
        for line in _summary_lines(m):
            print(line)
        print(f"outputs            {res.out_dir}/")
        print(f"  metrics.json     {res.out_dir / 'metrics.json'}")
        print(f"  trajectory.npz   {res.out_dir / 'trajectory.npz'}")
        if res.recording:
            print(f"  recording.rrd    {res.recording}  (open with: rerun {res.recording})")
        if res.video:
            print(f"  video.mp4        {res.video}")
        elif args.video:
            print(f"  video.mp4        not written: {res.video_error}")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    from experiments.config import to_toml
    from experiments.reference import reference_markdown

    if args.reference:
        print(reference_markdown(), end="")
        return 0
    if args.scenario is None:
        raise ScenarioError("config: give a SCENARIO (or --reference)")
    scenario = _load(args)
    print(to_toml(scenario, f"{scenario.name}: resolved from {scenario.source}"), end="")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from experiments.config import list_scenarios, load_scenario

    for name, path in list_scenarios().items():
        try:
            desc = load_scenario(path).description
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        print(f"{name}\t{desc}")
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    from experiments.figures import write_figures

    paths = write_figures(Path(args.run) if args.run else None, Path(args.out) if args.out else None)
    for p in paths:
        print(p)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from experiments.sweep import run_sweep_cli

    return run_sweep_cli(args)


def cmd_regress(args: argparse.Namespace) -> int:
    from experiments.regress import run_regress_cli

    return run_regress_cli(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from experiments.bench import run_bench_cli

    return run_bench_cli(args)


def cmd_soak(args: argparse.Namespace) -> int:
    from experiments.soak import run_soak_cli

    return run_soak_cli(args)


def cmd_metrics(args: argparse.Namespace) -> int:
    from experiments.io import atomic_write_json, dumps_json
    from experiments.schema import parse_assignment
    from experiments.trajectory_metrics import (
        export_run,
        load_recording,
        metrics_config,
        score_recording,
    )

    if args.export:
        path, _ = export_run(Path(args.trajectory), Path(args.export))
        print(path)
        return 0
    config = metrics_config([parse_assignment(a, "--set") for a in args.set])
    out = score_recording(load_recording(Path(args.trajectory)), config)
    if args.out:
        atomic_write_json(Path(args.out), out)
    else:
        print(dumps_json(out))
    return 0


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def _steps(text: str) -> int:
    value = _count(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _out_file(text: str) -> str:
    """A file to write at the end of a long command: refused at once when it cannot be one."""
    if not text.strip() or Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"expected a file path, got {text!r}"
                                         + (" (a directory)" if text.strip() else ""))
    return text


def _out_dir(text: str) -> str:
    """An output folder: refused at once when it names an existing file."""
    if not text.strip() or (Path(text).exists() and not Path(text).is_dir()):
        raise argparse.ArgumentTypeError(f"expected a folder, got {text!r}"
                                         + (" (a file)" if text.strip() else ""))
    return text


def cmd_view(args: argparse.Namespace) -> int:
    from experiments.viewer import ViewerOptions, run_viewer

    scenario = _load(args)  # --seed validated as the key `seed`, like `qolo run`'s
    opts = ViewerOptions(seed=scenario.seed, speed=args.speed, paused=args.paused,
                         max_steps=args.max_steps, crowd_count=args.crowd_count)
    run_viewer(scenario, opts, on_event=lambda line: print(f"qolo view: {line}", flush=True))
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with the bad-input contract: one line on stderr (no usage block), exit 2.
    Sub-command parsers are of this class too (``add_subparsers`` uses the parent's class)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="qolo", description="Qolo crowd-following testbed")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    def add_run_args(sp, default_video: bool):
        sp.add_argument("--seed", type=int, default=None, help="episode seed (default: the scenario's)")
        sp.add_argument("--video", action=argparse.BooleanOptionalAction, default=default_video,
                        help="render video.mp4 (EGL)")
        sp.add_argument("--rerun", action=argparse.BooleanOptionalAction, default=True,
                        help="write recording.rrd")
        sp.add_argument("--out", type=_out_dir, default=None,
                        help="output root (default: runs/): the run goes to OUT/<scenario>/<seed>, "
                             "or OUT/<scenario>/<seed>-<hash> when --set changes the scenario")
        sp.add_argument("--quiet", action="store_true", help="no progress bar or summary")
        add_set(sp)

    def add_set(sp):
        sp.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                        help="override a dotted key (repeatable), e.g. robot.v_max_mps=0.4")

    r = sub.add_parser("run", help="run one scenario in closed loop")
    r.add_argument("scenario", help="a name from `qolo scenarios` or a path to a .toml file")
    add_run_args(r, default_video=False)
    d = sub.add_parser("demo", help="run the demo scenario with video and recording")
    add_run_args(d, default_video=True)
    c = sub.add_parser("config", help="print the resolved configuration of a scenario as TOML")
    c.add_argument("scenario", nargs="?", default=None,
                   help="a name from `qolo scenarios` or a path to a .toml file (e.g. RUN/config.toml)")
    c.add_argument("--reference", action="store_true",
                   help="print the configuration reference (every key, type, default, range) as Markdown")
    add_set(c)
    sub.add_parser("scenarios", help="list shipped scenarios")
    f = sub.add_parser("figures", help="thesis-style figures of a run or a sweep (or, with no "
                                       "folder, of the DS: chapter 5)")
    f.add_argument("run", nargs="?", default=None,
                   help="a run folder (runs/<scenario>/<seed>, a sweep's cells/<cell>, a soak), "
                        "a sweep folder (runs/sweeps/<name>) or a regress folder")
    f.add_argument("--out", type=_out_dir, default=None,
                   help="output folder (default: RUN/figures or figures/)")
    sw = sub.add_parser("sweep", help="seeds x scenarios x parameters, resumable, aggregated")
    sw.add_argument("spec", help="a sweep file (.toml) or a name from experiments/sweeps/")
    sw.add_argument("--out", type=_out_dir, default=None, help="output folder (default: runs/sweeps/<name>)")
    sw.add_argument("--backend", choices=("local", "ray"), default="local")
    sw.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    sw.add_argument("--workers", type=_count, default=None,
                    help="local workers (default: cores; 0 runs the cells in this process)")
    sw.add_argument("--quiet", action="store_true")
    rg = sub.add_parser("regress", help="regression gates: a suite of scenarios x seeds vs a baseline")
    rg.add_argument("suite", nargs="?", default="default",
                    help="a suite file (.toml) or a name from experiments/suites/ (default: default)")
    rg.add_argument("--baseline", default=None, help="baseline JSON (default: the suite's own)")
    rg.add_argument("--update", action="store_true", help="rewrite the baseline from this run")
    rg.add_argument("--resume", action="store_true",
                    help="reuse finished runs in --out whose code, libraries and configuration match")
    rg.add_argument("--out", type=_out_dir, default=None,
                    help="output folder (default: runs/regress/<suite>)")
    rg.add_argument("--workers", type=_count, default=None, help="local workers (default: cores)")
    rg.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a dotted key in every case (repeatable), e.g. to gate a change")
    rg.add_argument("--quiet", action="store_true")
    b = sub.add_parser("bench", help="time every stage and the full step against thesis baselines")
    b.add_argument("--quick", action="store_true", help="fewer repeats (< 2 minutes)")
    b.add_argument("--json", type=_out_file, default=None,
                   help="write the results as JSON to this file")
    b.add_argument("--markdown", type=_out_file, default=None,
                   help="write a Markdown table to this file")
    so = sub.add_parser("soak", help="long run in a dense crowd with every fault injector on")
    so.add_argument("--steps", type=_steps, default=10000, help="control steps (>= 1)")
    so.add_argument("--seed", type=_count, default=0, help="episode seed (>= 0)")
    so.add_argument("--out", type=_out_dir, default=None,
                    help="output root (default: runs/): OUT/soak/<seed>")
    mt = sub.add_parser("metrics", help="metrics.json of a recorded trajectory (.npz or a CSV folder)")
    mt.add_argument("trajectory", help="a recording (.npz, or a folder of robot.csv, people.csv, "
                                       "task.toml), or a run folder with --export")
    mt.add_argument("--out", type=_out_file, default=None, help="write the JSON here (default: stdout)")
    mt.add_argument("--export", type=_out_file, default=None, metavar="FILE",
                    help="write the run folder TRAJECTORY as a recording .npz to FILE instead")
    mt.add_argument("--set", action="append", metavar="metrics.KEY=VALUE", default=[],
                    help="a metrics threshold (repeatable), e.g. metrics.band_m=0.5")
    vw = sub.add_parser("view", help="the closed loop in an interactive viewer (Space pauses, "
                                     "Right steps)")
    vw.add_argument("scenario", help="a name from `qolo scenarios` or a path to a .toml file")
    vw.add_argument("--seed", type=int, default=None, help="episode seed (default: the scenario's)")
    vw.add_argument("--speed", type=_positive, default=1.0, help="pace, x real time")
    vw.add_argument("--paused", action="store_true", help="start paused")
    vw.add_argument("--max-steps", type=_count, default=None, help="pause after N control steps")
    vw.add_argument("--crowd-count", type=_count, default=None, help="override the crowd's size")
    return p


#: What ``str.splitlines`` splits on, escaped: an error quoting a user's string stays one line.
_LINE_BREAKS = {c: repr(chr(c))[1:-1] for c in (0x0A, 0x0B, 0x0C, 0x0D, 0x1C, 0x1D, 0x1E, 0x85,
                                                0x2028, 0x2029)}


def _one_line(message: str) -> str:
    return message.translate(_LINE_BREAKS)


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse wrote its one line (or the help): its code, returned
        return exc.code if isinstance(exc.code, int) else 2
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        from sim.crowd.goal_seeking import kernel_choice

        kernel_choice()  # a bad QOLO_KERNELS is bad input, refused before anything runs
    except ValueError as exc:
        print(f"qolo: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    try:
        if args.command == "run":
            return cmd_run(args)
        if args.command == "demo":
            args.scenario = DEMO_SCENARIO
            return cmd_run(args, demo=True)
        if args.command == "config":
            return cmd_config(args)
        if args.command == "scenarios":
            return cmd_scenarios(args)
        if args.command == "figures":
            return cmd_figures(args)
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "regress":
            return cmd_regress(args)
        if args.command == "bench":
            return cmd_bench(args)
        if args.command == "soak":
            return cmd_soak(args)
        if args.command == "metrics":
            return cmd_metrics(args)
        if args.command == "view":
            return cmd_view(args)
    except (ScenarioError, FolderBusyError, UnsafeOutputError) as exc:
        print(f"qolo: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C does not cut the exit short
        print("qolo: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - last resort: one line, exit 1
        log.debug("unhandled", exc_info=True)
        print(f"qolo: error: {type(exc).__name__}: {_one_line(str(exc))}", file=sys.stderr)
        return 1
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
