"""Wrong-typed config values are one sentence naming the key (mtlfd.cli.value_types)."""

from __future__ import annotations

import copy
import re
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mtlfd.cli.value_types import check_value_types, merge_error
from mtlfd.paths import config_dir

#: The primary configs of the Hydra commands that have numeric keys (export and report have none).
CONFIGS = ["train", "dagger", "evaluate", "generate"]
#: Numeric keys whose ``_target_`` (Lightning's Trainer) takes strings too: ``devices=auto``,
#: ``val_check_interval="00:05:00"``; the check rightly lets a string through there.
TARGET_TAKES_STRINGS = {"trainer.devices", "trainer.val_check_interval"}


def _composed(name: str, overrides: list[str] | None = None) -> Any:
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(name, overrides=overrides or [])


def _numeric_keys(node: Any, path: str = "") -> Iterator[str]:
    """Dotted keys of every int/float leaf (bools and ``${...}`` interpolations excluded)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if path == "" and key == "hydra":
                continue
            yield from _numeric_keys(value, f"{path}.{key}" if path else str(key))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path


def _set(container: dict, key: str, value: Any) -> dict:
    changed = copy.deepcopy(container)
    *parents, name = key.split(".")
    node = changed
    for part in parents:
        node = node[part]
    node[name] = value
    return changed


@pytest.mark.parametrize("config_name", CONFIGS)
def test_a_string_for_any_numeric_key_is_named_with_its_key(config_name: str) -> None:
    reference = _composed(config_name)
    given = OmegaConf.to_container(reference)
    keys = [key for key in _numeric_keys(given) if key.removeprefix("dagger.") not in TARGET_TAKES_STRINGS]
    assert len(keys) >= 10, f"{config_name} has no numeric key to sweep"
    for key in keys:
        with pytest.raises(TypeError, match=rf"^{key} takes a number, not the string 'abc'$"):
            check_value_types(_set(given, key, "abc"), reference)
    check_value_types(given, reference)  # the unchanged config passes


def test_every_kind_of_value_is_checked() -> None:
    reference = _composed("train")
    given = OmegaConf.to_container(reference)
    cases = [
        ("data.batch_size", 8.5, None),  # a float where an int was: a number still
        ("data.batch_size", None, None),  # null is always allowed
        ("trainer.max_steps", "abc", "trainer.max_steps takes a number, not the string 'abc'"),
        ("model.aux_speed_input", "yes", "model.aux_speed_input takes true or false, not the string 'yes'"),
        ("model.aux_speed_input", 1, "model.aux_speed_input takes true or false, not 1"),
        ("data.augment", [1, 2], "data.augment takes a mapping (key: value), not a list [1, 2]"),
        (
            "data.augment.contrast.factor",
            ["x", 1.3],
            "data.augment.contrast.factor takes a list of numbers, not a list ['x', 1.3]",
        ),
    ]
    for key, value, said in cases:
        if said is None:
            check_value_types(_set(given, key, value), reference)
        else:
            with pytest.raises(TypeError, match=f"^{re.escape(said)}$"):
                check_value_types(_set(given, key, value), reference)


def test_a_target_s_type_hints_admit_values_that_the_reference_does_not() -> None:
    reference = _composed("train")
    given = OmegaConf.to_container(reference)
    check_value_types(_set(given, "trainer.devices", "auto"), reference)  # Trainer(devices: int | str)
    check_value_types(_set(given, "trainer.precision", "bf16-mixed"), reference)


def test_a_list_given_for_a_mapping_while_composing_is_one_sentence() -> None:
    with pytest.raises(Exception) as caught:
        _composed("train", ["data.augment=[a,b]"])
    assert merge_error(caught.value) == "data.augment takes a mapping (key: value), not [a,b]"


def test_the_command_refuses_a_wrong_typed_value_before_any_work() -> None:
    run = subprocess.run(
        [sys.executable, "-m", "mtlfd.cli.train", "data.val_fraction=abc", "sim=tiny"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert run.returncode == 2, run.stderr
    assert len(lines) == 1 and "data.val_fraction takes a number, not the string 'abc'" in lines[0]
