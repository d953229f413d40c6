"""Wrong-typed config values, refused before any work with one sentence naming the key.

Hydra types an override by its text (``data.batch_size=abc`` is a string, ``data.augment=[a, b]`` a
list) and OmegaConf keeps whatever it is given, so a value of the wrong type used to surface deep in
the run, as a Python comparison error naming no key. Every Hydra command therefore compares the
composed config with its *reference*: the same config composed with the same config-group choices
(``sim=tiny``, ``experiment=...``, sweep jobs included) but without the value overrides. Where a
value differs from the reference it must keep the reference's kind:

* a number stays a number (an int where a float was is fine);
* ``true`` / ``false`` stays a bool;
* a mapping stays a mapping, a list a list, and a list of numbers holds numbers;
* ``null`` is always allowed, and a reference that is ``null`` or a string says nothing.

Keys the reference lacks (added with ``+``) are not checked. Under a node with ``_target_`` (the
Trainer, the optimiser, ...) the target's own type hints take precedence, so ``trainer.devices=auto``
or ``trainer.precision=bf16-mixed`` stay valid although the reference holds a number there.
"""

from __future__ import annotations

import contextlib
import inspect
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

#: Marks a value that could not be resolved (a broken interpolation is reported later, by OmegaConf).
_UNRESOLVED = object()


def value_overrides(overrides: Sequence[str], is_group: typing.Callable[[str], bool]) -> list[str]:
    """The overrides that set values (``data.batch_size=8``), not config-group choices (``sim=tiny``).

    Args:
        overrides: a job's overrides, as Hydra records them (``HydraConfig.get().overrides.task``).
        is_group: whether a key names a config group (``hydra/launcher``, ``sim``).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    return [text for text, o in zip(overrides, parsed, strict=True) if not is_group(o.key_or_group)]


def check_job_values(config_name: str, cfg: Any) -> None:
    """Checks ``cfg``, the running Hydra job's config, against its reference (see the module docstring).

    Composes the reference only when the job has value overrides (a plain run costs nothing).

    Raises:
        TypeError: one sentence naming the key, the type it takes and the value given.
    """
    from hydra import compose
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    hydra_cfg = HydraConfig.get()
    overrides = list(hydra_cfg.overrides.task)
    loader = GlobalHydra.instance().config_loader()

    def is_group(key: str) -> bool:
        return bool(loader.get_group_options(key))

    values = value_overrides(overrides, is_group)
    if not values:
        return
    groups = [o for o in overrides if o not in values]
    reference = compose(config_name, overrides=groups)
    check_value_types(OmegaConf.to_container(cfg), reference, cfg)


def check_value_types(given: Mapping[str, Any], reference: Any, resolver: Any | None = None) -> None:
    """Refuses the first value of ``given`` whose type is not the one ``reference`` has at its key.

    Args:
        given: the config to check, as plain containers, not resolved (``${...}`` strings stay).
        reference: the reference config (a ``DictConfig``, resolved on demand).
        resolver: the ``DictConfig`` that ``given`` came from, to resolve its interpolations
            (default: values are taken as they are).

    Raises:
        TypeError: ``"<key> takes <kind>, not <value>"``, one sentence.
    """
    from omegaconf import OmegaConf

    expected = OmegaConf.to_container(reference)
    for key, value, want in _differences(given, expected, ""):
        value = _resolved(resolver, key, value)
        want = _resolved(reference, key, want)
        kind = _expected_kind(value, want)
        if kind is None or _target_accepts(given, key, value):
            continue
        raise TypeError(f"{key} takes {kind}, not {_describe(value)}")


def merge_error(err: BaseException) -> str | None:
    """One sentence for Hydra's "Error merging override k=v" when ``v`` has the wrong kind, else None.

    OmegaConf refuses a list given for a mapping (``data.augment=[a, b]``) or a mapping for a list
    while Hydra composes, with two lines ("Cannot merge DictConfig with ListConfig") that do not say
    what the key takes; this turns them into the sentence of :func:`check_value_types`.
    """
    cause = err.__cause__
    text = str(err.args[0]) if err.args else ""
    if not text.startswith("Error merging override ") or "Cannot merge" not in str(cause):
        return None
    kinds = {dict: "a mapping (key: value)", list: "a list"}
    key, kind = getattr(cause, "full_key", None), kinds.get(getattr(cause, "object_type", None))
    if not key or not kind:
        return None
    given = text.removeprefix("Error merging override ").split("=", 1)[-1]
    return f"{key} takes {kind}, not {given}"


def _differences(given: Any, expected: Any, path: str) -> Iterator[tuple[str, Any, Any]]:
    """``(dotted key, value, reference value)`` where ``given`` differs, recursing into mappings."""
    if isinstance(given, Mapping) and isinstance(expected, Mapping):
        for key, value in given.items():
            if key in expected:
                yield from _differences(value, expected[key], f"{path}.{key}" if path else str(key))
    elif not _same(given, expected):
        yield path, given, expected


def _same(a: Any, b: Any) -> bool:
    """Equal with equal types all the way down (``1 == True`` in Python, but a bool is not a number)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, list):
        return len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _resolved(cfg: Any, key: str, value: Any) -> Any:
    """``value``, or the value ``key`` resolves to in ``cfg`` when it is an interpolation string."""
    if cfg is None or not (isinstance(value, str) and "${" in value):
        return value
    from omegaconf import OmegaConf

    with contextlib.suppress(Exception):  # a broken interpolation: OmegaConf names it when it is used
        resolved = OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
        return OmegaConf.to_container(resolved, resolve=True) if OmegaConf.is_config(resolved) else resolved
    return _UNRESOLVED


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _expected_kind(value: Any, want: Any) -> str | None:
    """What ``want``'s kind of value is called, when ``value`` is not of that kind; else None."""
    if value is None or want is None or _UNRESOLVED in (value, want):
        return None
    if _is_number(want):
        return None if _is_number(value) else "a number"
    if isinstance(want, bool):
        return None if isinstance(value, bool) else "true or false"
    if isinstance(want, Mapping):
        return None if isinstance(value, Mapping) else "a mapping (key: value)"
    if isinstance(want, list):
        if not isinstance(value, list):
            return "a list"
        if want and all(_is_number(w) for w in want) and not all(_is_number(v) for v in value):
            return "a list of numbers"
    return None


def _describe(value: Any) -> str:
    """The given value in words: ``the string 'abc'``, ``a list [1, 2]``, ``a mapping {...}``."""
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        return f"a list {value}"
    if isinstance(value, Mapping):
        return f"a mapping {dict(value)}"
    return f"{value!r}"


def _target_accepts(given: Mapping[str, Any], key: str, value: Any) -> bool:
    """Whether ``key`` is an argument of its node's ``_target_`` whose type hint admits ``value``."""
    *parents, name = key.split(".")
    node: Any = given
    for part in parents:
        node = node.get(part) if isinstance(node, Mapping) else None
    target = node.get("_target_") if isinstance(node, Mapping) else None
    if not isinstance(target, str):
        return False
    from hydra.utils import get_object

    try:
        obj = get_object(target)
        hints = typing.get_type_hints(obj.__init__ if isinstance(obj, type) else obj)
    except Exception:  # an unimportable target, or unreadable hints: reported when it is instantiated
        return False
    return name in hints and _admits(hints[name], value)


def _admits(hint: Any, value: Any) -> bool:
    """A loose ``isinstance`` for type hints: unions, ``Literal``, ``Optional``, ``list[int]``, ``Any``."""
    origin = typing.get_origin(hint)
    if hint is Any or hint is inspect.Parameter.empty:
        return True
    if origin is typing.Literal:
        return value in typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_admits(arg, value) for arg in typing.get_args(hint))
    cls = origin or hint
    if not isinstance(cls, type):
        return True  # a TypeVar, a Protocol, ...: not ours to judge
    if cls is float and _is_number(value):
        return True
    if cls in (int, float) and isinstance(value, bool):
        return False
    return isinstance(value, cls)
