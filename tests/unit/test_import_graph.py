"""Commands that only read a configuration answer at once: loading, validating and rejecting a
scenario, ``qolo --help`` and ``qolo scenarios`` import none of the libraries that take seconds to
import (scikit-learn, CasADi, osqp, SciPy, rerun, matplotlib, mediapy, dm_control, gymnasium,
numba).

Each case runs in a fresh interpreter (this process has imported everything already) and reports
which of those top-level packages ended up in ``sys.modules``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Seconds of CPU each to import (scikit-learn alone ~6 s on a loaded machine); SciPy and osqp
#: are here because ``scipy.optimize`` / ``scipy.sparse`` alone cost more than numpy + MuJoCo.
HEAVY = ("sklearn", "casadi", "osqp", "scipy", "rerun", "matplotlib", "mediapy", "dm_control",
         "gymnasium", "numba")

_REPORT = textwrap.dedent(
    """
    import json, sys
    heavy = {heavy!r}
    print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & set(heavy))),
          file=sys.__stderr__)
    """
)


def _heavy_imported(code: str) -> list:
    """The HEAVY packages imported by running ``code`` in a fresh interpreter (it must succeed)."""
    script = textwrap.dedent(code) + _REPORT.format(heavy=HEAVY)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stderr.strip().splitlines()[-1])


def _cli(*argv: str) -> str:
    """Code running ``qolo ARGV`` in-process: ``rc`` its exit code, ``err`` its stderr."""
    return f"""
        import contextlib, io
        from experiments.cli import main
        _err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(_err):
            try:
                rc = main({list(argv)!r})
            except SystemExit as exc:  # argparse's --help
                rc = exc.code
        err = _err.getvalue()
        """


#: After ``_cli``: the command rejected its input with qolo's one-line error (not argparse's).
_BAD_INPUT = 'assert rc == 2 and err.startswith("qolo: error: "), (rc, err)\n'


def test_loading_validating_and_rejecting_a_scenario_imports_no_heavy_library():
    code = """
        from experiments.config import load_scenario, resolve_scenario, with_overrides
        from experiments.schema import ScenarioError

        path = resolve_scenario("demo_crowd_follow")
        sc = load_scenario(path, [("robot.v_max_mps", 0.4)])
        sc = with_overrides(sc, {"seed": 3, "pipeline.control.controller": "bounded_mpc"})
        assert sc.seed == 3
        for bad in ({"robot.no_such_key": 1}, {"robot.v_max_mps": float("nan")}):
            try:
                with_overrides(sc, bad)
            except ScenarioError:
                pass
            else:
                raise AssertionError(f"accepted {bad}")
        try:
            load_scenario(path, [("pipeline.perception.method", "no_such_method")])
        except ScenarioError:
            pass
        else:
            raise AssertionError("accepted an unknown perception method")
        """
    assert _heavy_imported(code) == []


def test_qolo_help_imports_no_heavy_library():
    assert _heavy_imported(_cli("--help") + "assert rc == 0\n") == []


def test_qolo_scenarios_loads_every_shipped_scenario_without_heavy_libraries():
    assert _heavy_imported(_cli("scenarios") + "assert rc == 0\n") == []


def test_qolo_config_and_its_errors_import_no_heavy_library():
    code = (_cli("config", "demo_crowd_follow") + "assert rc == 0\n"
            + _cli("config", "demo_crowd_follow", "--set", "robot.v_max_mps=abc") + _BAD_INPUT)
    assert _heavy_imported(code) == []


def test_bad_input_to_run_view_sweep_and_regress_is_reported_before_heavy_imports():
    code = (_cli("run", "no_such_scenario") + _BAD_INPUT
            + _cli("run", "demo_crowd_follow", "--set", "robot.no_such_key=1") + _BAD_INPUT
            + _cli("view", "demo_crowd_follow", "--seed", "-1") + _BAD_INPUT
            + _cli("sweep", "no_such_sweep") + _BAD_INPUT
            + _cli("regress", "no_such_suite") + _BAD_INPUT)
    assert _heavy_imported(code) == []


def test_building_the_stack_still_imports_its_solvers():
    """The probe sees a heavy import when one happens: the lazy imports are deferred, not lost."""
    code = """
        from pipeline.control import make_controller
        from pipeline.perception.dbscan import dbscan_labels
        import numpy as np

        from experiments.config import load_scenario, resolve_scenario

        path = resolve_scenario("demo_crowd_follow")
        sc = load_scenario(path, [("pipeline.control.controller", "bounded_mpc")])
        make_controller(sc.pipeline.control)  # osqp (an NMPC's CasADi build takes longer)
        dbscan_labels(np.zeros((4, 2)))
        """
    assert {"osqp", "sklearn"} <= set(_heavy_imported(code))


def test_bench_reports_the_cli_startup_ratio_against_its_goal():
    from experiments.bench_report import GOALS, goal_report
    from experiments.bench_startup import bench_cli_startup
    from experiments.bench_timing import BenchConfig

    rates: dict = {}
    bench_cli_startup(BenchConfig(startup_repeats=1), rates)
    config, floor = rates["cli.startup.config_cpu_s"], rates["cli.startup.import_numpy_mujoco_cpu_s"]
    assert config > 0 and floor > 0
    assert rates["cli.startup.ratio"] == config / floor
    assert GOALS["cli.startup.ratio"][1:] == ("<=", 2.0)
    assert goal_report({}, rates)["cli.startup.ratio"]["value"] == rates["cli.startup.ratio"]


def test_bench_startup_refuses_a_command_that_fails():
    from experiments.bench_startup import child_cpu_s

    with pytest.raises(RuntimeError, match="exited 3"):
        child_cpu_s([sys.executable, "-c", "import sys; sys.exit(3)"])
