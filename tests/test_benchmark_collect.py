"""benchmarks/collect.py: docs/speed.md is the benchmarks' results, collected."""

from __future__ import annotations

from fixtures_scripts import load_script

from mtlfd.paths import REPO_ROOT

collect = load_script("benchmarks/collect.py")


def test_docs_speed_is_what_collect_writes_from_the_results() -> None:
    """A figure edited into docs/speed.md by hand, or a results file not collected, fails here."""
    assert (REPO_ROOT / "docs" / "speed.md").read_text() == collect.collect(), (
        "docs/speed.md differs from the results files: run python benchmarks/collect.py"
    )


def test_a_section_reads_its_scripts_own_results_folder() -> None:
    assert collect.results_file("roofline", "roofline.py") == REPO_ROOT / "benchmarks/results/roofline.md"
    study = collect.results_file("summary", "experiments/encoder_choice/encoder_choice.py")
    assert study == REPO_ROOT / "experiments/encoder_choice/results/summary.md" and study.is_file()
