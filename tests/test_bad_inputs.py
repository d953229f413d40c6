"""A handful of the bad inputs of ``scripts/bad_inputs.py`` (docs/reliability.md): one line, exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from fixtures_scripts import load_script

bad_inputs = load_script("scripts/bad_inputs.py")
CASES = {case.id: case for case in bad_inputs.CASES}


def test_the_table_tries_at_least_30_inputs_of_every_console_script() -> None:
    assert len(CASES) >= 30
    assert {case.argv[0] for case in CASES.values()} == set(bad_inputs.MODULES)


@pytest.mark.parametrize(
    "case_id", ["train_batch_size", "train_split_views", "generate_annotator", "dataset_merge_typo"]
)
def test_bad_input_is_one_sentence_with_exit_code_2(case_id: str, tmp_path: Path) -> None:
    row = bad_inputs.try_case(CASES[case_id], tmp_path)
    assert row["ok"], row
    assert row["code"] == 2 and len(row["lines"]) == 1 and row["lines"][0].startswith("mtlfd-")


@pytest.mark.slow
@pytest.mark.parametrize(
    "case_id", ["train_nan_data", "train_truncated", "dataset_verify_nan", "dataset_verify_missing_chunk"]
)
def test_damaged_datasets(case_id: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    work = tmp_path_factory.getbasetemp() / "bad_inputs"
    bad_inputs.make_fixtures(work, with_checkpoint=False)
    row = bad_inputs.try_case(CASES[case_id], work)
    assert row["ok"], row
