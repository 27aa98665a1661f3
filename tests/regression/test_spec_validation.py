"""Sweep and suite files are validated whole before anything runs or is written, and write only
inside the output folder: every refusal is one line naming the file and the key, exit 2, and no
folder.  Baselines are refused unless they are of the suite, complete and finite."""

from __future__ import annotations

import json
import re
import sys
import textwrap
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.sweep import load_sweep, run_sweep
from experiments.sweep_spec import EPISODE_METRICS, is_episode_metric

SCENARIO = """
name = "spec_probe"
duration_s = 0.5
[robot]
start = [0.0, 0.0, 0.0]
[goal]
position = [3.0, 0.0]
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""

SUITE = """
name = "probe"
seeds = [0, 1]
[[cases]]
scenario = "probe.toml"
"""


def _refused(capsys, argv, tmp: Path, key: str, out: Path) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # qolo's own errors start "qolo: error:", argparse's "qolo <command>: error:"
    assert len(err) == 1 and re.match(r"qolo( \w+)?: error: ", err[0]) and key in err[0], err
    assert not out.exists(), "a refused run wrote its output folder"
    return err[0]


def _sweep(tmp: Path, body: str) -> Path:
    (tmp / "probe.toml").write_text(SCENARIO)
    spec = tmp / "spec.toml"
    spec.write_text(textwrap.dedent(body))
    return spec


# ------------------------------------------------------------------------ sweep files
@pytest.mark.parametrize("body, key", [
    # the same dotted key, quoted and bare: TOML keeps both, one would silently win
    ('scenarios = ["probe.toml"]\n[grid]\n"robot.v_max_mps" = [0.3, 0.4]\nrobot.v_max_mps = [0.5, 0.6]\n',
     "grid.robot.v_max_mps"),
    ('scenarios = ["probe.toml"]\n[set]\n"robot.v_max_mps" = 0.3\n[set.robot]\nv_max_mps = 0.4\n',
     "set.robot.v_max_mps"),
    ('scenarios = ["probe.toml"]\n[[cases]]\n"robot.v_max_mps" = 0.3\nrobot.v_max_mps = 0.4\n',
     "cases[0].robot.v_max_mps"),
    ('scenarios = ["probe.toml"]\n[objective]\nterms = { "motion.distance_cost" = 1.0, '
     'motion.distance_cost = 2.0 }\n', "objective.terms.motion.distance_cost"),
    ('scenarios = ["probe.toml"]\n[objective]\nterms = { "motion.distanse_cost" = 1.0 }\n',
     "objective.terms.motion.distanse_cost"),
    ('scenarios = ["probe.toml"]\nseeds = [1180591620717411303424]\n', "seeds"),  # 2^70
    ('scenarios = ["probe.toml"]\nseeds = [9223372036854775807, 0]\n', None),  # 2^63 - 1: valid
    ('kind = "function"\nfunction = "subprocess:call"\n[set]\nargs = ["touch", "PWNED"]\n', "function"),
    ('kind = "function"\nfunction = "os:system"\n', "function"),
    ('kind = "function"\nfunction = "builtins:exec"\n', "function"),
    ('kind = "function"\nfunction = "numpy:save"\n', "function"),
    ('kind = "function"\nfunction = "experiments.gain_grid:_grid_index"\n', "function"),
    ('kind = "function"\nfunction = "experiments.gain_grid:gain_grid_cell"\n'
     '[objective]\nterms = { cost = 1.0 }\n', "objective.terms.cost"),
])
def test_sweep_spec_refused_whole_before_anything_runs(tmp_path, capsys, monkeypatch, body, key):
    monkeypatch.chdir(tmp_path)
    spec = _sweep(tmp_path, body)
    argv = ["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet", "--workers", "0"]
    if key is None:
        assert load_sweep(spec).seeds == (2**63 - 1, 0)
        return
    line = _refused(capsys, argv, tmp_path, key, tmp_path / "o")
    assert str(spec) in line
    assert not (tmp_path / "PWNED").exists()


def test_function_module_is_imported_only_after_the_spec_validates(tmp_path, capsys, monkeypatch):
    (tmp_path / "sidefx_module.py").write_text(
        "from pathlib import Path\nPath(__file__).with_name('IMPORTED').write_text('x')\n"
        "def cell(params, seed):\n    return {'v': 1.0}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = _sweep(tmp_path, 'kind = "function"\nfunction = "sidefx_module:cell"\nseeds = [-1]\n')
    _refused(capsys, ["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"], tmp_path,
             "seeds", tmp_path / "o")
    assert not (tmp_path / "IMPORTED").exists() and "sidefx_module" not in sys.modules


def test_negative_workers_refused_before_any_folder(tmp_path, capsys):
    spec = _sweep(tmp_path, 'scenarios = ["probe.toml"]\nseeds = [0]\n')
    _refused(capsys, ["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "-1"],
             tmp_path, "--workers", tmp_path / "o")


def huge_int_cell(params, seed):
    return {"big": params["n"], "seed_echo": seed}


huge_int_cell.metric_names = ("big", "seed_echo")


def test_integers_beyond_int64_still_reach_the_parquet_table(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    spec = _sweep(tmp_path, """
        kind = "function"
        function = "tests.regression.test_spec_validation:huge_int_cell"
        seeds = [0, 9223372036854775807]
        [grid]
        n = [1, 1180591620717411303424]
    """)
    res = run_sweep(load_sweep(spec), tmp_path / "out", workers=0)
    assert not res.failed
    table = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert sorted(int(r["param.n"]) for r in table) == [1, 1, 2**70, 2**70]
    assert sorted(r["seed"] for r in table) == [0, 0, 2**63 - 1, 2**63 - 1]
    assert (tmp_path / "out" / "groups.parquet").is_file()


# ------------------------------------------------------------------------ suites
def _suite(tmp: Path, text: str = SUITE) -> Path:
    (tmp / "probe.toml").write_text(SCENARIO)
    (tmp / "suite.toml").write_text(text)
    return tmp / "suite.toml"


@pytest.mark.parametrize("edit, key", [
    (lambda s: s + '[gates."colisions"]\nbetter = "lower"\nabs_margin = 1.0\n', "gates.colisions"),
    (lambda s: s.replace('name = "probe"', 'name = "prøbe"'), "name"),
    (lambda s: s + '[[cases]]\nscenario = "probe.toml"\nid = "../escape"\n', "cases[1].id"),
    (lambda s: s + '[[cases]]\nscenario = "probe.toml"\nid = "spec_probe"\n', "cases[1].id"),
    (lambda s: s.replace("seeds = [0, 1]", 'seeds = [0, 1]\nbaseline = "/tmp/elsewhere.json"'),
     "baseline"),
    (lambda s: s.replace("seeds = [0, 1]", 'seeds = [0, 1]\nbaseline = "../up.json"'), "baseline"),
    (lambda s: s.replace('scenario = "probe.toml"',
                         'scenario = "probe.toml"\nset = { "robot.v_max_mps" = 0.3, robot = { v_max_mps = 0.4 } }'),
     "cases[0].set.robot.v_max_mps"),
])
def test_suite_refused_whole_before_anything_runs(tmp_path, capsys, edit, key):
    suite = _suite(tmp_path, edit(SUITE))
    for extra in ([], ["--update"]):
        _refused(capsys, ["regress", str(suite), "--out", str(tmp_path / "o"), "--workers", "0",
                          "--quiet", *extra], tmp_path, key, tmp_path / "o")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe.toml", "suite.toml"]


def test_regress_negative_workers_refused_before_any_folder(tmp_path, capsys):
    suite = _suite(tmp_path)
    _refused(capsys, ["regress", str(suite), "--update", "--out", str(tmp_path / "o"),
                      "--workers", "-1"], tmp_path, "--workers", tmp_path / "o")


GATED = ["success", "collisions", "min_clearance_m", "target.mean_error_m", "target.p95_error_m",
         "goal.time_to_goal_s", "motion.derivative_cost", "solver_failures"]


def _baseline(**edit) -> dict:
    doc = {"suite": "probe", "seeds": [0, 1],
           "cases": {"spec_probe": {m: {"0": 1.0, "1": 1.0} for m in GATED}}}
    doc["cases"]["spec_probe"]["target.mean_error_m"] = {"0": None, "1": None}  # n/a: allowed
    for v in edit.values():
        v(doc)
    return doc


def _set(path, value):
    def apply(doc):
        node = doc
        for p in path[:-1]:
            node = node[p]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return apply


@pytest.mark.parametrize("edit, text_edit, key", [
    (_set(["cases", "spec_probe", "min_clearance_m", "1"], float("nan")), None,
     "cases.spec_probe.min_clearance_m.1: expected a finite number or null, got 'NaN'"),
    (_set(["cases", "spec_probe", "collisions", "0"], float("inf")), None,
     "cases.spec_probe.collisions.0: expected a finite number or null, got 'Infinity'"),
    (None, lambda t: t.replace("1.0", "NaN"), "got 'NaN'"),  # an all-NaN baseline
    (_set(["cases", "spec_probe", "success", "1"], KeyError), None, "cases.spec_probe.success"),
    (_set(["cases", "spec_probe", "solver_failures"], KeyError), None,
     "cases.spec_probe.solver_failures"),
    (_set(["cases", "spec_probe", "success", "0"], "1.0"), None, "cases.spec_probe.success.0"),
    (_set(["cases", "spec_probe", "success", "0"], True), None, "cases.spec_probe.success.0"),
    (_set(["cases", "other_case"], {}), None, "cases.other_case"),
    (_set(["cases", "spec_probe"], KeyError), None, "cases.spec_probe"),
    (_set(["seeds"], [0, 1, 2]), None, "seeds"),
    (_set(["suite"], "default"), None, "suite"),
])
def test_baseline_not_of_the_suite_or_not_finite_is_refused(tmp_path, capsys, edit, text_edit, key):
    suite = _suite(tmp_path)
    doc = _baseline(**({"e": edit} if edit else {}))
    text = json.dumps(doc)  # NaN / Infinity as Python's json writes them
    if text_edit:
        text = text_edit(text)
    (tmp_path / "probe.baseline.json").write_text(text)
    _refused(capsys, ["regress", str(suite), "--out", str(tmp_path / "o"), "--workers", "0",
                      "--quiet"], tmp_path, key, tmp_path / "o")


# ------------------------------------------------------------------------ metric names
def test_every_metric_an_episode_writes_is_a_known_metric(tmp_path):
    """The names objectives and gates are checked against cover what episodes write (drift)."""
    from experiments.aggregate import flatten_metrics
    from experiments.config import load_scenario, resolve_scenario
    from experiments.runner import run_episode

    keys = set()
    for name, sets in [("fault_solver", []), ("crowd_circle_crossing", [("metrics.counterfactual", True)]),
                       ("thesis_ch6_moving_target", [])]:
        sc = load_scenario(resolve_scenario(name), [("duration_s", 0.5), *sets])
        res = run_episode(sc, seed=0, out_dir=tmp_path / name, video=False, rerun=False, progress=False)
        keys |= set(flatten_metrics(res.metrics)) - {"scenario", "seed"}
    unknown = sorted(k for k in keys if not is_episode_metric(k))
    assert not unknown
    assert EPISODE_METRICS <= keys | {"goal.time_to_goal_s"}  # every listed name is written
    assert not is_episode_metric("colisions") and not is_episode_metric("compute.")
