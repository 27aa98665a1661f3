"""Smoke test of the ch. 5 streamline figures (a subset, to keep the suite fast)."""

from __future__ import annotations

import subprocess
import sys



def test_importing_planning_does_not_import_matplotlib():
    code = (
        "import sys, pipeline.planning;"
        "bad = [m for m in ('matplotlib', 'mujoco', 'rerun', 'sim', 'experiments') if m in sys.modules];"
        "assert not bad, bad;"
        "import experiments.tooling.planning_figures, experiments.tooling.planning_cases;"
        "assert 'matplotlib' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_plot_thesis_figures_writes_png_files(tmp_path):
    from experiments.tooling.planning_figures import figure_specs, plot_thesis_figures

    assert len(figure_specs()) >= 16
    paths = plot_thesis_figures(tmp_path, only=["fig5_06", "fig5_15"])
    assert [p.name for p in paths] == ["fig5_06_single_obstacle.png", "fig5_15_attractor_inside_obstacle.png"]
    for p in paths:
        assert p.stat().st_size > 10_000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
