"""A small name -> component registry (after fvcore's, with mmengine's duplicate check).

Research components (encoders, fusion modules, heads, experts, sensors, suites, ...) are chosen by a
short name in YAML (``encoder: {type: resnet50}``). A registry maps that name to a class or factory,
fails loudly on duplicates, and lists the valid names when asked for an unknown one.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class RegistryError(KeyError):
    """An unknown or duplicate name; ``str()`` gives the one-sentence message."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Registry(Generic[T]):
    """Maps short names to components of one kind.

    Args:
        kind: what the registry holds, used in messages (e.g. ``"encoder"``).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, T] = {}
        self._origins: dict[str, str] = {}

    def register(self, name: str | None = None, obj: T | None = None) -> Any:
        """Registers ``obj`` under ``name``; usable as ``@REG.register("x")`` or ``REG.register("x", f)``.

        Raises:
            RegistryError: if ``name`` is already taken (silent overwrites hide plugin clashes).
        """

        def _add(target: T) -> T:
            key = name or getattr(target, "__name__", None)
            if not key:
                raise ValueError(f"cannot infer a {self.kind} name for {target!r}; pass one")
            if key in self._entries:
                if self._entries[key] is target:  # re-importing the same module is harmless
                    return target
                module = inspect.getmodule(target)
                mine, theirs = (module.__name__ if module else ""), self._origins[key]
                if mine.startswith("mtlfd.") and not theirs.startswith("mtlfd."):  # a plugin came first
                    raise RegistryError(
                        f"{self.kind} '{key}' of {theirs} takes the name of a built-in ({mine}); "
                        f"rename the plugin's {self.kind}"
                    )
                raise RegistryError(
                    f"{self.kind} '{key}' is already registered (by {self._origins[key]}); pick another name"
                )
            self._entries[key] = target
            module = inspect.getmodule(target)
            self._origins[key] = module.__name__ if module else "<unknown>"
            return target

        return _add if obj is None else _add(obj)

    def get(self, name: str) -> T:
        """Returns the component called ``name``.

        Raises:
            RegistryError: naming the valid choices when ``name`` is unknown.
        """
        if name not in self._entries:
            raise RegistryError(f"unknown {self.kind} '{name}'; {self.valid_names()}")
        return self._entries[name]

    def build(self, cfg: Mapping[str, Any] | str, **extra: Any) -> Any:
        """Builds a component from ``{"type": name, **kwargs}`` (or a bare name), plus ``extra`` kwargs."""
        factory, kwargs = self.check(cfg)
        return factory(**kwargs, **extra)

    def check(self, cfg: Mapping[str, Any] | str) -> tuple[Callable[..., Any], dict[str, Any]]:
        """Checks ``{"type": name, **kwargs}`` without building it: a known name, options it takes.

        Returns:
            The factory and the options, as :meth:`build` uses them.

        Raises:
            RegistryError: no ``type``, or an unknown one (listing the valid names).
            ValueError: an option the component does not take (listing those it does).
        """
        if isinstance(cfg, str):
            cfg = {"type": cfg}
        kwargs = {k: v for k, v in dict(cfg).items() if k != "type"}
        if "type" not in cfg:
            raise RegistryError(f"{self.kind} config has no 'type'; {self.valid_names()}")
        factory: Callable[..., Any] = self.get(cfg["type"])  # type: ignore[assignment]
        self._check_options(str(cfg["type"]), factory, kwargs)
        return factory, kwargs

    def _check_options(self, name: str, factory: Callable[..., Any], options: Mapping[str, Any]) -> None:
        """Raises one ValueError for an option ``factory`` does not take, listing those it does.

        A factory that takes ``**kwargs``, or whose signature cannot be read, is not checked.
        """
        try:
            parameters = inspect.signature(factory).parameters.values()
        except (TypeError, ValueError):
            return
        if any(p.kind is p.VAR_KEYWORD for p in parameters):
            return
        known = [p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        unknown = sorted(set(options) - set(known))
        if unknown:
            options = ", ".join(known) or "none"
            raise ValueError(f"{self.kind} '{name}' has no option '{unknown[0]}'; its options: {options}")

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._entries)

    def valid_names(self) -> str:
        """``"valid names: a, b"`` for error messages, or a sentence saying that nothing is registered.

        An empty registry means that nothing has imported the modules that fill it (the built-ins, a
        plugin), and an empty list of valid names would not tell the user that.
        """
        if not self._entries:
            return (
                f"no {self.kind} is registered at all (load the built-ins and plugins first: "
                "mtlfd.plugins.load_all())"
            )
        return f"valid names: {', '.join(self.names())}"

    def unregister(self, name: str) -> None:
        """Removes ``name`` (tests use it to restore global state)."""
        self._entries.pop(name, None)
        self._origins.pop(name, None)

    def snapshot(self) -> dict[str, T]:
        """A copy of the entries, to restore with :meth:`restore`."""
        return dict(self._entries)

    def restore(self, entries: Mapping[str, T]) -> None:
        """Restores the entries saved by :meth:`snapshot`."""
        for key in set(self._entries) - set(entries):
            self.unregister(key)
        self._entries.update(entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"
