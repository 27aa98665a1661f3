"""The shipped default suite passes its committed baseline (`qolo regress`, every case × 5 seeds)."""

from experiments.regress import load_suite, run_regress


def test_default_suite_passes_its_committed_baseline(tmp_path):
    suite = load_suite("default")
    res = run_regress(suite, tmp_path, workers=2)
    assert len(res.rows) >= 40
    assert not res.regressions, (tmp_path / "report.md").read_text()
