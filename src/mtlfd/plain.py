"""One way to turn configs into plain Python: dicts, lists and scalars.

Configs arrive as OmegaConf nodes (from Hydra), as dicts a user built, or as a mix of both. What is
saved (checkpoint hyper-parameters, dataset cards, JSON results) and what crosses a process boundary
(worker arguments) must be plain, so every module converts with :func:`to_plain`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def to_plain(value: Any) -> Any:
    """``value`` deep-copied into plain dicts (string keys), lists and scalars.

    OmegaConf nodes are resolved first (interpolations become their values); mappings and sequences
    (tuples included, strings and bytes excepted) are converted recursively.
    """
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(value, DictConfig | ListConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, str | bytes):
        return [to_plain(v) for v in value]
    return value
