"""Fuzz of sweep spec files: random finite, non-finite, huge and tiny numbers in every numeric
field, random strings in names and paths, random grid keys.  Every ``qolo sweep`` ends with exit 0
(strict JSON, files only under ``--out``) or exit 2 (one line naming the file, nothing written).

The default suite validates many specs in-process and runs the few small valid ones inline, plus
a handful of real ``qolo sweep`` subprocesses with a time bound; ``-m slow`` runs many more.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from experiments.cli import main
from experiments.regress import DEFAULT_GATES, load_suite
from experiments.schema import ScenarioError
from experiments.sweep import expand_cells, load_sweep
from experiments.sweep_spec import is_episode_metric

ROOT = Path(__file__).resolve().parents[2]
TIME_BOUND_S = 300  # a hang detector for one subprocess sweep of at most a few 0.1 s episodes

BASE = """
name = "fuzz_base"
duration_s = 0.1
[robot]
start = [0.0, -0.5, 0.0]
[goal]
position = [3.0, 0.0]
[[obstacles]]
shape = "circle"
center = [1.5, 0.5]
radius_m = 0.3
[pipeline]
perception_source = "ground_truth"
[pipeline.control]
controller = "go_to_goal"
[pipeline.planning]
attractor = "goal"
"""


def fuzz_cell(params, seed):
    """A function cell: echoes its numeric parameters (the sweep must carry them faithfully)."""
    return {"seed": seed, "n_params": len(params),
            "first": next((float(v) for v in params.values()
                           if isinstance(v, (int, float)) and not isinstance(v, bool)), 0.0)}


fuzz_cell.metric_names = ("seed", "n_params", "first")


# Keys of the typed tree whose values leave an episode's length alone (``duration_s`` and the
# control period set it: a valid huge duration is a long run, not a bug), keys that do not exist,
# and keys in the sections checked as a whole (``faults``, ``sim.people_detector``).
KNOWN_KEYS = ["robot.v_max_mps", "robot.mass_kg", "robot.start", "goal.position", "goal.tolerance_m",
              "pipeline.planning.max_speed_mps", "pipeline.control.go_to_goal.k_omega",
              "sim.people_detector.miss_rate", "sim.people_detector.position_noise_m",
              "sim.lidar.beams", "sim.lidar.max_range_m", "sim.noise.input_frac", "metrics.band_m",
              "metrics.min_seen_share", "obstacles.0.radius_m", "obstacles.0.center",
              "obstacles.3.center", "faults.lidar_dropout", "faults.range_spikes.0.start_s",
              "sim.people_detector.bogus", "faults.bogus_kind", "seed", "name", "target.start"]
SEGMENT = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=8)
RANDOM_KEY = st.lists(SEGMENT, min_size=1, max_size=4).map(".".join)
KEY = st.one_of(st.sampled_from(KNOWN_KEYS), RANDOM_KEY)
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=24)
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-10.0, max_value=10.0),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-3, max_value=10),
    st.sampled_from([0, 1, -1, 0.5, 1e-300, 5e-324, -1e-300, 1e300, 1.7976931348623157e308,
                     math.inf, -math.inf, math.nan, 2**63 - 1]),
)
LEAF = st.one_of(NUMBER, NUMBER, st.booleans(), TEXT, st.lists(NUMBER, max_size=3))
VALUE = st.one_of(LEAF, st.lists(st.dictionaries(st.sampled_from(["start_s", "duration_s", "kind", "x"]),
                                                 LEAF, max_size=3), max_size=2))
GENERATOR = st.builds(lambda g, a: {g: a}, st.sampled_from(["linspace", "arange"]),
                      st.lists(NUMBER, min_size=2, max_size=4))
CANDIDATES = st.one_of(st.lists(VALUE, min_size=0, max_size=3), GENERATOR, LEAF)


@st.composite
def sweep_docs(draw) -> Dict[str, Any]:
    doc: Dict[str, Any] = {}
    if draw(st.booleans()):
        doc["name"] = draw(st.one_of(TEXT, st.sampled_from(["fuzz", "..", ".", "-x", "a/b", "ok.1"])))
    if draw(st.booleans()):
        doc["description"] = draw(TEXT)
    function = draw(st.integers(0, 4)) == 0
    if function:
        doc["kind"] = "function"
        doc["function"] = draw(st.one_of(
            st.just("tests.properties.test_sweep_fuzz:fuzz_cell"), TEXT,
            st.sampled_from(["experiments.gain_grid:nothing", "no.such.module:f", "math"])))
    else:
        doc["scenarios"] = draw(st.one_of(
            st.just(["base.toml"]), st.lists(st.one_of(st.just("base.toml"), TEXT), max_size=2),
            st.sampled_from(["base.toml", "../../etc/passwd", "/nonexistent/x.toml", ""])))
    seeds = draw(st.one_of(st.none(), NUMBER, st.lists(NUMBER, max_size=3),
                           st.lists(st.integers(0, 3), min_size=1, max_size=2, unique=True)))
    if seeds is not None:
        doc["seeds"] = seeds
    if draw(st.booleans()):
        doc["set"] = draw(st.dictionaries(KEY, VALUE, max_size=3))
    if draw(st.booleans()):
        doc["grid"] = draw(st.dictionaries(KEY, CANDIDATES, max_size=2))
    if draw(st.integers(0, 3)) == 0:
        doc["cases"] = draw(st.lists(st.dictionaries(KEY, VALUE, max_size=2), max_size=2))
    if draw(st.booleans()):
        doc["objective"] = {"terms": draw(st.dictionaries(st.one_of(KEY, TEXT), NUMBER, max_size=2))}
        if draw(st.booleans()):
            doc["objective"]["normalize"] = draw(st.one_of(st.booleans(), NUMBER))
    if draw(st.booleans()):
        doc["summary"] = {"metrics": draw(st.lists(st.one_of(KEY, TEXT), max_size=3))}
    if draw(st.booleans()):
        doc["episode"] = {"rerun": draw(st.one_of(st.booleans(), NUMBER)), "video": False}
    if draw(st.integers(0, 9)) == 0:
        doc[draw(SEGMENT)] = draw(LEAF)
    return doc


VALID_KEYS = {"robot.v_max_mps": (0.1, 1.5), "pipeline.planning.max_speed_mps": (0.1, 1.0),
              "pipeline.control.go_to_goal.k_omega": (0.1, 5.0), "metrics.band_m": (0.1, 2.0),
              "sim.people_detector.miss_rate": (0.0, 1.0), "goal.tolerance_m": (0.05, 2.0)}


@st.composite
def plausible_docs(draw) -> Dict[str, Any]:
    """Mostly valid specs (small finite values of real keys), so that many fuzz cases run."""
    doc: Dict[str, Any] = {"scenarios": ["base.toml"],
                           "seeds": draw(st.lists(st.integers(0, 5), min_size=1, max_size=2, unique=True))}
    keys = draw(st.lists(st.sampled_from(sorted(VALID_KEYS)), max_size=2, unique=True))
    grid = {}
    for k in keys:
        lo, hi = VALID_KEYS[k]
        grid[k] = draw(st.one_of(
            st.lists(st.floats(lo, hi), min_size=1, max_size=2),
            st.builds(lambda a, b: {"linspace": [a, b, 2]}, st.floats(lo, hi), st.floats(lo, hi)),
            st.lists(NUMBER, min_size=1, max_size=1)))
    doc["grid"] = grid
    if draw(st.booleans()):
        doc["objective"] = {"terms": {"motion.distance_cost": draw(NUMBER)}}
    if draw(st.booleans()):
        doc["episode"] = {"rerun": draw(st.booleans())}
    return doc


DOCS = st.one_of(sweep_docs(), plausible_docs())


# ----------------------------------------------------------------- a TOML writer for any doc
def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)  # always quoted: any string, dots kept literal


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: Dict[str, Any]) -> str:
    lines: List[str] = []
    tables = {}
    for k, v in doc.items():
        if k in ("set", "grid", "objective", "summary", "episode") and isinstance(v, dict):
            tables[k] = v
        elif k == "cases" and isinstance(v, list):
            tables[k] = v
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in tables.items():
        if k == "cases":
            for case in v:
                lines += ["", "[[cases]]"] + [f"{_key(a)} = {_value(b)}" for a, b in case.items()]
        else:
            lines += ["", f"[{k}]"] + [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------- checks
def _refuse(c):
    raise ValueError(f"non-strict JSON constant {c}")


def _tree(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _check_exit_0(work: Path, out: Path, before: set) -> None:
    created = _tree(work) - before
    assert all(p == "out" or p.startswith("out" + os.sep) for p in created), created
    for f in out.rglob("*.json"):
        json.loads(f.read_text(encoding="utf-8"), parse_constant=_refuse)
    assert (out / "results.csv").is_file() and (out / "summary.txt").is_file()


def _check_exit_2(err: str, spec: Path, work: Path, before: set) -> None:
    lines = err.strip().splitlines()
    # qolo's own errors start "qolo: error:", argparse's "qolo sweep: error:"
    assert len(lines) == 1 and lines[0].startswith(("qolo: error: ", "qolo sweep: error: ")), err
    assert "Traceback" not in err
    assert _tree(work) == before, "a refused sweep wrote files"


def _fuzz_in_process(doc: Dict[str, Any], max_run_cells: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "base.toml").write_text(BASE, encoding="utf-8")
        spec = work / "spec.toml"
        spec.write_text(to_toml(doc), encoding="utf-8")
        try:
            cells = expand_cells(load_sweep(spec))
        except ScenarioError as exc:
            assert "\n" not in str(exc) and str(spec) in str(exc), str(exc)
            cells = None
        if cells is not None and len(cells) > max_run_cells:
            event("valid, not run (too many cells)")
            return  # valid, too many cells to run here (the spec was validated as a whole)
        before = _tree(work)
        err = io.StringIO()
        cwd = os.getcwd()
        os.chdir(work)  # a default output folder would land here
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                rc = main(["sweep", str(spec), "--out", str(work / "out"), "--quiet", "--workers", "0"])
        finally:
            os.chdir(cwd)
        event(f"exit {rc}")
        if cells is None:
            assert rc == 2, err.getvalue()
            _check_exit_2(err.getvalue(), spec, work, before)
        else:
            assert rc == 0, err.getvalue()
            _check_exit_0(work, work / "out", before)


def _fuzz_subprocess(doc: Dict[str, Any]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "base.toml").write_text(BASE, encoding="utf-8")
        spec = work / "spec.toml"
        spec.write_text(to_toml(doc), encoding="utf-8")
        try:
            n = len(expand_cells(load_sweep(spec)))
        except ScenarioError:
            n = 0
        if n > 4:
            return
        before = _tree(work)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        r = subprocess.run([sys.executable, "-m", "experiments.cli", "sweep", str(spec), "--out",
                            str(work / "out"), "--quiet", "--workers", "1"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=TIME_BOUND_S)
        assert r.returncode in (0, 2), r.stderr
        event(f"subprocess exit {r.returncode}")
        if r.returncode == 2:
            _check_exit_2(r.stderr, spec, work, before)
        else:
            _check_exit_0(work, work / "out", before)


QUICK = settings(max_examples=100, suppress_health_check=[HealthCheck.too_slow,
                                                         HealthCheck.data_too_large])


@QUICK
@given(DOCS)
def test_sweep_spec_fuzz_ends_in_exit_0_or_2(doc):
    _fuzz_in_process(doc, max_run_cells=2)


@settings(max_examples=2, suppress_health_check=[HealthCheck.too_slow])
@given(DOCS)
def test_sweep_cli_fuzz_in_a_subprocess_is_bounded(doc):
    _fuzz_subprocess(doc)


LONG_EXAMPLES = 2000
LONG_SUBPROCESS_EXAMPLES = 40


@pytest.mark.slow
@settings(max_examples=LONG_EXAMPLES, suppress_health_check=[HealthCheck.too_slow,
                                                            HealthCheck.data_too_large])
@given(DOCS)
def test_sweep_spec_fuzz_long(doc):
    _fuzz_in_process(doc, max_run_cells=4)


@pytest.mark.slow
@settings(max_examples=LONG_SUBPROCESS_EXAMPLES, suppress_health_check=[HealthCheck.too_slow])
@given(DOCS)
def test_sweep_cli_fuzz_long(doc):
    _fuzz_subprocess(doc)


# ----------------------------------------------------------------- the findings, one class each
# Each class below protects one way a spec used to be accepted (or to run, or to write) wrongly;
# the default suite replays a few derandomized examples, ``-m slow`` many more.
DOTTED_KEY = st.sampled_from(sorted(VALID_KEYS))
SMALL = st.lists(st.floats(0.1, 1.0), min_size=1, max_size=2)


def _spelled(key: str, quoted: bool) -> str:
    return json.dumps(key) if quoted else key


@st.composite
def duplicated_key_specs(draw) -> Tuple[str, str]:
    """A grid, set or cases table with one dotted key in two spellings (quoted and bare)."""
    key = draw(DOTTED_KEY)
    table = draw(st.sampled_from(["grid", "set", "cases"]))
    a, b = (draw(SMALL), draw(SMALL)) if table == "grid" else (draw(st.floats(0.1, 1.0)),) * 2
    first_quoted = draw(st.booleans())
    head = "[[cases]]" if table == "cases" else f"[{table}]"
    body = (f'scenarios = ["base.toml"]\nseeds = [0]\n{head}\n'
            f"{_spelled(key, first_quoted)} = {_value(a)}\n{_spelled(key, not first_quoted)} = {_value(b)}\n")
    where = "cases[0]" if table == "cases" else table
    return body, f"{where}.{key}"


STDLIB_FUNCTIONS = st.builds(lambda m, a: f"{m}:{a}", st.sampled_from(sorted(sys.stdlib_module_names)),
                             st.sampled_from(["call", "system", "run", "exec", "eval", "main", "open"]))
REFUSED_FUNCTIONS = st.one_of(
    STDLIB_FUNCTIONS,
    st.sampled_from(["builtins:exec", "subprocess:call", "os:system", "numpy:save", "pytest:main",
                     "shutil:rmtree", "experiments.cli:_one_line", "experiments..x:f", ":f", "f:",
                     "experiments.gain_grid:gain_grid_cell:x", "os.path:join"]),
    TEXT.filter(lambda t: ":" not in t and t.isprintable()))  # TOML refuses raw control characters


@st.composite
def huge_seed_or_metric_specs(draw) -> Tuple[str, Optional[str]]:
    """Seeds beyond int64 and objective terms of unknown metrics: refused naming the key."""
    seeds = draw(st.lists(st.one_of(st.integers(0, 3), st.integers(2**63 - 2, 2**80)), min_size=1,
                          max_size=2, unique=True))
    metric = draw(st.one_of(st.sampled_from(["motion.distance_cost", "success", "social.time_intimate_s"]),
                            KEY, TEXT))
    body = (f'scenarios = ["base.toml"]\nseeds = {_value(seeds)}\n[objective]\n'
            f"terms = {{ {_key(metric)} = 1.0 }}\n")
    if any(s > 2**63 - 1 for s in seeds):
        return body, "seeds"
    if not is_episode_metric(metric):
        return body, "objective.terms"
    return body, None


def _refused_in_process(body: str, key: str, argv_tail=()) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "base.toml").write_text(BASE, encoding="utf-8")
        spec = work / "spec.toml"
        spec.write_text(body, encoding="utf-8")
        before = _tree(work)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["sweep", str(spec), "--out", str(work / "out"), "--quiet", "--workers", "0",
                       *argv_tail])
        assert rc == 2, err.getvalue()
        _check_exit_2(err.getvalue(), spec, work, before)
        assert key in err.getvalue(), err.getvalue()


FINDINGS = settings(max_examples=25, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FINDINGS_LONG = settings(max_examples=400, derandomize=True, deadline=None,
                         suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _duplicate_keys(case) -> None:
    body, key = case
    _refused_in_process(body, key)


def _function_refs(ref) -> None:
    body = f'kind = "function"\nfunction = {_value(ref)}\n[set]\nargs = ["touch", "PWNED"]\n'
    module = ref.partition(":")[0]
    imported = module in sys.modules
    _refused_in_process(body, "function")
    assert imported or module not in sys.modules, "a refused function reference was imported"


def _seeds_and_metrics(case) -> None:
    body, key = case
    if key is None:  # valid: expands (not run here: the seeds may be huge but are int64)
        assert expand_sweep_text(body)
        return
    _refused_in_process(body, key)


def _workers(n) -> None:
    _refused_in_process('scenarios = ["base.toml"]\nseeds = [0]\n', "--workers",
                        ("--workers", str(n)))


def expand_sweep_text(body: str):
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "base.toml").write_text(BASE, encoding="utf-8")
        (Path(tmp) / "spec.toml").write_text(body, encoding="utf-8")
        return expand_cells(load_sweep(Path(tmp) / "spec.toml"))


class TestFindings:
    """Derandomized and small: the default suite."""

    @FINDINGS
    @given(duplicated_key_specs())
    def test_a_key_in_two_spellings_is_refused(self, case):
        _duplicate_keys(case)

    @FINDINGS
    @given(REFUSED_FUNCTIONS)
    def test_functions_outside_the_project_are_refused_unimported(self, ref):
        _function_refs(ref)

    @FINDINGS
    @given(huge_seed_or_metric_specs())
    def test_huge_seeds_and_unknown_objective_metrics_are_refused(self, case):
        _seeds_and_metrics(case)

    @FINDINGS
    @given(st.integers(-(2**70), -1))
    def test_negative_workers_are_refused_before_any_folder(self, n):
        _workers(n)


@pytest.mark.slow
class TestFindingsLong:
    @FINDINGS_LONG
    @given(duplicated_key_specs())
    def test_a_key_in_two_spellings_is_refused(self, case):
        _duplicate_keys(case)

    @FINDINGS_LONG
    @given(REFUSED_FUNCTIONS)
    def test_functions_outside_the_project_are_refused_unimported(self, ref):
        _function_refs(ref)

    @FINDINGS_LONG
    @given(huge_seed_or_metric_specs())
    def test_huge_seeds_and_unknown_objective_metrics_are_refused(self, case):
        _seeds_and_metrics(case)


# ----------------------------------------------------------------- suites and baselines
GATED = [g.metric for g in DEFAULT_GATES]
SUITE_NAME = st.one_of(st.just("fz"), TEXT, st.sampled_from(["prøbe", "..", "-x", "a/b", "ok.1"]))
CASE_ID = st.one_of(st.none(), st.just("c1"), TEXT, st.sampled_from(["../x", "/abs", ".hidden", "ok"]))
BASELINE_PATH = st.one_of(st.none(), st.sampled_from(["/tmp/qolo-fuzz-elsewhere.json", "../up.json",
                                                     "ok.json", "sub/../ok.json", "x.txt"]), TEXT)
GATE_NAME = st.one_of(st.sampled_from(["colisions", "success", "motion.path_length_m",
                                       "social.time_intimate_s", "compute."]), KEY)
BASELINE_VALUE = st.one_of(st.floats(-5, 5), st.none(), st.just(math.nan), st.just(math.inf),
                           st.just("1.0"), st.booleans())


@st.composite
def suites(draw) -> Tuple[str, str]:
    """A suite file and a baseline for it, both perturbed: (suite TOML, baseline JSON text)."""
    def sometimes(strategy, usual):  # mostly valid, so that a good share of the suites run
        return draw(strategy) if draw(st.integers(0, 3)) == 0 else usual

    name = sometimes(SUITE_NAME, "fz")
    seeds = draw(st.lists(st.integers(0, 3), min_size=1, max_size=2, unique=True))
    ids = [sometimes(CASE_ID, f"c{k}") for k in range(draw(st.integers(1, 2)))]
    lines = [f"name = {_value(name)}", f"seeds = {_value(seeds)}"]
    base_path = sometimes(BASELINE_PATH, None)
    if base_path is not None:
        lines.append(f"baseline = {_value(base_path)}")
    for i in ids:
        lines += ["[[cases]]", 'scenario = "base.toml"'] + ([f"id = {_value(i)}"] if i is not None else [])
    gates = sometimes(st.lists(GATE_NAME, max_size=2, unique=True), [])
    for g in gates:
        lines += [f"[gates.{_key(g)}]", 'better = "lower"', "abs_margin = 1.0"]
    metrics = GATED + [g for g in gates if g not in GATED]
    doc = {"suite": name if draw(st.integers(0, 9)) else "other", "seeds": seeds,
           "cases": {(i if i is not None else "fuzz_base"): {m: {str(s): 0.5 for s in seeds} for m in metrics}
                     for i in ids}}
    for _ in range(sometimes(st.integers(1, 2), 0)):  # perturb a value, drop one, or add a seed
        case = draw(st.sampled_from(sorted(doc["cases"])))
        m = draw(st.sampled_from(metrics))
        what = draw(st.sampled_from(["value", "value", "drop", "seed"]))
        if m not in doc["cases"][case]:  # dropped by an earlier perturbation
            continue
        if what == "value":
            doc["cases"][case][m][str(seeds[0])] = draw(BASELINE_VALUE)
        elif what == "drop":
            del doc["cases"][case][m]
        else:
            doc["seeds"] = seeds + [7]
    return "\n".join(lines) + "\n", json.dumps(doc)


def _suite_fuzz(case) -> None:
    suite_text, baseline_text = case
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "base.toml").write_text(BASE, encoding="utf-8")
        suite = work / "suite.toml"
        suite.write_text(suite_text, encoding="utf-8")
        try:
            s = load_suite(str(suite))
            Path(s.baseline).write_text(baseline_text, encoding="utf-8")
        except ScenarioError:
            pass
        elsewhere = Path("/tmp/qolo-fuzz-elsewhere.json")
        before = _tree(work)
        err = io.StringIO()
        cwd = os.getcwd()
        os.chdir(work)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                rc = main(["regress", str(suite), "--out", str(work / "out"), "--workers", "0", "--quiet"])
        finally:
            os.chdir(cwd)
        event(f"regress exit {rc}")
        assert not elsewhere.exists()
        if rc == 2:
            _check_exit_2(err.getvalue(), suite, work, before)
            return
        assert rc in (0, 1), err.getvalue()
        assert (work / "out" / "report.json").is_file(), err.getvalue()  # 1 = a gate, not an error
        created = _tree(work) - before
        assert all(p == "out" or p.startswith("out" + os.sep) for p in created), created
        for f in (work / "out").rglob("*.json"):
            json.loads(f.read_text(encoding="utf-8"), parse_constant=_refuse)


class TestSuiteFindings:
    """Suites and baselines: exit 0/1 with strict files under --out, or exit 2 writing nothing."""

    @settings(max_examples=15, derandomize=True, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(suites())
    def test_suite_and_baseline_fuzz(self, case):
        _suite_fuzz(case)


@pytest.mark.slow
class TestSuiteFindingsLong:
    @FINDINGS_LONG
    @given(suites())
    def test_suite_and_baseline_fuzz(self, case):
        _suite_fuzz(case)
