"""The Registry: decorator registration, duplicate refusal, helpful unknown-name errors, build, restore."""

from __future__ import annotations

import pytest

from mtlfd.registries import ENCODERS
from mtlfd.registry import Registry, RegistryError
from mtlfd.training.train import load_components


def test_register_get_build_and_list() -> None:
    reg: Registry = Registry("widget")

    @reg.register("square")
    def square(side: float, scale: float = 1.0) -> float:
        return side * side * scale

    reg.register("cube", lambda side: side**3)
    assert reg.names() == ["cube", "square"] and "square" in reg and len(reg) == 2
    assert reg.get("square") is square
    assert reg.build({"type": "square", "side": 3}, scale=2.0) == 18.0
    assert reg.build("cube", side=2) == 8


def test_duplicates_and_unknown_names_are_clear_errors() -> None:
    reg: Registry = Registry("widget")
    reg.register("a", int)
    reg.register("a", int)  # the same object again (a re-import) is harmless
    with pytest.raises(
        RegistryError, match=r"widget 'a' is already registered \(by builtins\); pick another name"
    ):
        reg.register("a", float)
    with pytest.raises(RegistryError, match=r"^unknown widget 'b'; valid names: a$"):
        reg.get("b")
    with pytest.raises(RegistryError, match="widget config has no 'type'"):
        reg.build({"side": 1})


def test_conftest_restores_registries_between_tests_part1() -> None:
    load_components()
    ENCODERS.register("temporary_test_encoder", object)
    assert "temporary_test_encoder" in ENCODERS


def test_conftest_restores_registries_between_tests_part2() -> None:
    assert "temporary_test_encoder" not in ENCODERS
