"""The one preset mechanism: named, read-only configurations of one kind.

Every config dataclass with named settings keeps them in a :class:`Presets`
(``PIPELINE_PRESETS``, ``SURF_PRESETS``, ...). Looking up an unknown name
raises :class:`UnknownPresetError`, a ``ValueError`` naming the kind and the
choices, wherever it happens.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any, Generic, TypeVar

__all__ = ["Presets", "UnknownPresetError"]

C = TypeVar("C")


class UnknownPresetError(ValueError, KeyError):
    """A preset name that is not one of the kind's presets.

    A ``ValueError`` (a bad argument value) that older ``except KeyError``
    callers also catch.
    """

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class Presets(Mapping[str, C], Generic[C]):
    """Named configurations of one kind.

    Parameters
    ----------
    kind : str
        What the presets configure (``"pipeline"``, ``"SURF"``), for errors.
    presets : mapping of str to config
        The named configurations (frozen dataclasses, usually).

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Conf:
    ...     k: int = 1
    >>> P = Presets("demo", {"small": Conf(1), "big": Conf(8)})
    >>> P.get_conf("big", k=9)
    Conf(k=9)
    """

    def __init__(self, kind: str, presets: Mapping[str, C]):
        self.kind = kind
        self._presets = dict(presets)

    def __getitem__(self, name: str) -> C:
        try:
            return self._presets[name]
        except (KeyError, TypeError):
            raise UnknownPresetError(
                f"unknown {self.kind} preset {name!r}; expected one of {sorted(self._presets)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._presets

    def __iter__(self) -> Iterator[str]:
        return iter(self._presets)

    def __len__(self) -> int:
        return len(self._presets)

    def __repr__(self) -> str:
        return f"Presets({self.kind!r}, {sorted(self._presets)})"

    def get_conf(self, name: str, **overrides: Any) -> C:
        """The preset ``name`` with fields replaced by ``overrides``."""
        conf = self[name]
        if overrides:
            if not dataclasses.is_dataclass(conf) or isinstance(conf, type):
                raise TypeError(f"{self.kind} preset {name!r} is not a dataclass; overrides need one")
            names = {f.name for f in dataclasses.fields(conf)}
            bad = sorted(set(overrides) - names)
            if bad:
                raise ValueError(f"unknown {self.kind} setting(s) {bad}; expected some of {sorted(names)}")
            conf = dataclasses.replace(conf, **overrides)
        return conf

    def resolve(self, conf: C | str, **overrides: Any) -> C:
        """A conf given by preset name or as an object, with overrides."""
        if isinstance(conf, str):
            return self.get_conf(conf, **overrides)
        expected = {type(c) for c in self._presets.values()}
        if len(expected) == 1 and not isinstance(conf, tuple(expected)):
            name = next(iter(expected)).__name__
            raise TypeError(f"config: expected a {name} or a {self.kind} preset name, got {type(conf).__name__}")
        if overrides:
            return dataclasses.replace(conf, **overrides)  # type: ignore[type-var]
        return conf
