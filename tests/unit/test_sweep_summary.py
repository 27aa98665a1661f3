"""Sweep summaries: glob summary metrics expand to what the cells wrote, the Markdown table has
one row per group with mean ± 95 % t-interval, the figure groups bars by scenario."""

from __future__ import annotations

import math

from experiments.aggregate import (
    Aggregate,
    expand_metrics,
    group_stats,
    markdown_table,
    plot_summary,
)


def _group(scenario, policy, values):
    g = {"scenario": scenario, "param.pipeline.policy": policy, "n": len(values["collisions"]),
         "n_failed": 0}
    for m, vals in values.items():
        g[f"{m}.mean"], g[f"{m}.std"], g[f"{m}.ci95"] = group_stats(vals)
    return g


GROUPS = (
    _group("crowd_a", "ds_mpc", {"collisions": [1, 2, 3], "social.time_intimate_s": [0.5, 0.7, 0.6]}),
    _group("crowd_a", "orca", {"collisions": [0, 0, 1], "social.time_intimate_s": [0.1, 0.2, 0.3]}),
    _group("crowd_b", "ds_mpc", {"collisions": [4, 4, 4], "social.intrusions_personal": [2, 3, 4]}),
    _group("crowd_b", "orca", {"collisions": [2, 3, 4]}),
)


def test_glob_summary_metrics_expand_to_the_metrics_present_sorted():
    got = expand_metrics(["collisions", "social.*", "not_written", "collisions"], GROUPS)
    assert got == ("collisions", "social.intrusions_personal", "social.time_intimate_s",
                   "not_written")


def test_markdown_table_has_a_row_per_group_with_t_intervals():
    metrics = expand_metrics(["collisions", "social.*", "not_written"], GROUPS)
    md = markdown_table(Aggregate((), GROUPS, metrics, None, (), ()))
    lines = md.strip().splitlines()
    assert lines[0] == ("| scenario | policy | n | `collisions` | `social.intrusions_personal` | "
                        "`social.time_intimate_s` |")  # a metric no group has is left out
    assert len(lines) == 2 + len(GROUPS)
    # ds_mpc on crowd_a: collisions 1, 2, 3 → mean 2, t(0.975, 2) · 1 / √3 = 2.48
    assert lines[2].startswith("| crowd_a | ds_mpc | 3 | 2 ± 2.5 |")
    assert "n/a" in lines[4]  # crowd_b / ds_mpc has no time_intimate_s
    ci = GROUPS[0]["collisions.ci95"]
    assert math.isclose(ci, 4.302652729749464 / math.sqrt(3), rel_tol=1e-9)


def test_summary_figure_groups_bars_by_scenario(tmp_path):
    metrics = expand_metrics(["collisions", "social.*"], GROUPS)
    out = plot_summary(Aggregate((), GROUPS, metrics, None, (), ()), (), tmp_path / "s.png", "t")
    assert out.stat().st_size > 5000
