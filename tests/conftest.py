"""Shared test isolation: registries are global state, and no test may reach the network or a display."""

from __future__ import annotations

import pytest

from mtlfd import registries
from mtlfd.plugins import load_builtins
from mtlfd.registry import Registry

# Built-ins are registered once, before any snapshot, so restoring never drops one that a test
# happened to import first.
load_builtins()


@pytest.fixture(autouse=True)
def _isolate_globals(monkeypatch: pytest.MonkeyPatch):
    """Snapshots every registry and restores it after the test; wandb offline, matplotlib headless."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    regs = [r for r in vars(registries).values() if isinstance(r, Registry)]
    saved = [(r, r.snapshot()) for r in regs]
    yield
    for reg, entries in saved:
        reg.restore(entries)
