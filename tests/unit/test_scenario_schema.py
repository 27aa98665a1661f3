"""Malformed scenarios give one clear error line naming file and key, and exit code 2."""

import pytest

from experiments.cli import main
from experiments.config import list_scenarios, load_scenario

GOOD = """
name = "ok"
duration_s = 1.0
[goal]
position = [1.0, 0.0]
"""


def _write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text,needle",
    [
        (GOOD + "\n[robot]\nstart = [0, 0, 0]\nwheels = 3\n", "robot.wheels: unknown key"),
        (GOOD + "\n[robot]\nstart = 'here'\n", "robot.start: expected a list of 3 values"),
        (GOOD.replace("duration_s = 1.0", "duration_s = -1"), "duration_s"),
        (GOOD + "\n[[obstacles]]\nshape = 'blob'\n", "obstacles[0].shape: expected one of circle"),
        (GOOD + "\n[sim.lidar]\nbeams = 0\n", "sim.lidar.beams"),
        (GOOD + "\n[sim.physics]\ntimestep_s = 0.0\n", "sim.physics.timestep_s"),
        (GOOD + "\n[pipeline.control]\nhorizon = 'long'\n", "pipeline.control.horizon: expected an integer"),
        ("name = 'x'\nduration_s = [\n", "malformed TOML"),
        ("name = 'x'\n", "a scenario needs a [goal] or a [target]"),
        (GOOD + "\nspeed = 1\n", "speed: unknown key"),
    ],
)
def test_malformed_scenario_gives_one_clear_error_and_exit_code_2(tmp_path, capsys, text, needle):
    path = _write(tmp_path, text)
    code = main(["run", str(path), "--out", str(tmp_path / "runs"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and needle in err, err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("metrics.json"))


def test_missing_scenario_file_exits_2(tmp_path, capsys):
    code = main(["run", str(tmp_path / "nope.toml"), "--quiet"])
    assert code == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_unknown_scenario_name_exits_2(capsys):
    assert main(["run", "no_such_scenario", "--quiet"]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_every_shipped_scenario_parses():
    shipped = list_scenarios()
    assert shipped
    for name, path in shipped.items():
        sc = load_scenario(path)
        assert sc.name == name
        assert sc.description


def test_scenarios_command_lists_name_then_description(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = set(list_scenarios())
    assert {ln.split("\t")[0] for ln in lines} == names
    assert all(len(ln.split("\t")) == 2 and ln.split("\t")[1] for ln in lines)
