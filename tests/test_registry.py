"""The Registry: decorator registration, duplicate refusal, helpful unknown-name errors, build, restore."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mtlfd.registry import Registry, RegistryError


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


INNER = """
from mtlfd.registries import ENCODERS


def test_a_registers():
    ENCODERS.register("temporary_test_encoder", object)
    assert "temporary_test_encoder" in ENCODERS


def test_b_sees_it_gone():
    assert "temporary_test_encoder" not in ENCODERS
"""


def test_conftest_restores_registries_between_tests(tmp_path: Path) -> None:
    # An inner session with the real conftest, in a fixed order: the second test fails unless the
    # conftest restored the registry after the first (a pair of outer tests would rely on run order).
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(INNER)
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path / "test_inner.py")],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-2000:]
    assert "2 passed" in run.stdout


def test_an_option_the_component_does_not_take_is_one_sentence_listing_its_options() -> None:
    reg: Registry = Registry("widget")

    @reg.register("box")
    class Box:
        def __init__(self, side: int = 1, *, colour: str = "red") -> None:
            self.side, self.colour = side, colour

    @reg.register("open")
    def open_factory(**options: object) -> dict:  # takes anything: not checked
        return options

    assert reg.build({"type": "box", "side": 2, "colour": "blue"}).colour == "blue"
    with pytest.raises(ValueError, match=r"^widget 'box' has no option 'size'; its options: side, colour$"):
        reg.build({"type": "box", "size": 2})
    assert reg.build({"type": "open", "anything": 1}) == {"anything": 1}
