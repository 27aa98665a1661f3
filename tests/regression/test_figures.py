"""`qolo figures RUN` writes the thesis-style plots of a run."""

import tomllib

from experiments.cli import main
from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode


def test_figures_of_a_run_are_written(tmp_path, capsys):
    data = tomllib.loads(list_scenarios()["thesis_ch6_static_ellipses"].read_text())
    data["duration_s"] = 2.0
    res = run_episode(parse_scenario(data, "t"), seed=0, out_dir=tmp_path / "run", rerun=False)
    assert (res.out_dir / "config.toml").is_file()
    assert main(["figures", str(res.out_dir)]) == 0
    written = capsys.readouterr().out.split()
    names = {p.rsplit("/", 1)[-1] for p in written}
    assert {"run_scene.png", "run_inputs.png", "run_input_derivatives.png", "run_stage_times.png"} <= names
    for p in written:
        assert (tmp_path / "run" / "figures" / p.rsplit("/", 1)[-1]).stat().st_size > 1000


def test_figures_of_a_missing_run_exit_2(tmp_path):
    assert main(["figures", str(tmp_path / "nope")]) == 2
