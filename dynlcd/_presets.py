"""The one preset mechanism: named, read-only configurations of one kind.

Every config dataclass with named settings keeps them in a :class:`Presets`
of frozen dataclasses: the library's (``PIPELINE_PRESETS``, ``SURF_PRESETS``,
...), every experiment module's ``confs`` and ``data_synth.presets.PRESETS``.
Looking up an unknown name raises :class:`UnknownPresetError`, a
``ValueError`` naming the kind and the choices, and an override of a field
the config does not have a ``ValueError`` naming the field and the fields,
wherever it happens (:func:`replace_fields` is the one implementation).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any, Generic, TypeVar

__all__ = ["Presets", "UnknownPresetError", "replace_fields"]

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
        """The preset ``name`` with fields replaced by ``overrides``.

        Raises
        ------
        UnknownPresetError
            ``name`` is not one of the presets.
        ValueError
            An override names no field of the preset.
        """
        conf = self[name]
        return replace_fields(conf, overrides, self.kind) if overrides else conf

    def resolve(self, conf: C | str, **overrides: Any) -> C:
        """A conf given by preset name or as an object, with overrides.

        Raises
        ------
        UnknownPresetError
            ``conf`` is a name that is not one of the presets.
        TypeError
            ``conf`` is neither a name nor a config of the presets' class.
        ValueError
            An override names no field.
        """
        if isinstance(conf, str):
            return self.get_conf(conf, **overrides)
        expected = {type(c) for c in self._presets.values()}
        if len(expected) == 1 and not isinstance(conf, tuple(expected)):
            name = next(iter(expected)).__name__
            raise TypeError(f"config: expected a {name} or a {self.kind} preset name, got {type(conf).__name__}")
        return replace_fields(conf, overrides, self.kind)


def replace_fields(conf: C, overrides: Mapping[str, Any], kind: str = "config") -> C:
    """``dataclasses.replace(conf, **overrides)``, naming any unknown field.

    The one place a preset's fields are overridden (:meth:`Presets.get_conf`,
    :meth:`Presets.resolve`, ``dynlcd.experiments.resolve_conf``).

    Raises
    ------
    TypeError
        ``conf`` is not a dataclass instance.
    ValueError
        An override names no field of ``conf``.
    """
    if not dataclasses.is_dataclass(conf) or isinstance(conf, type):
        raise TypeError(f"{kind}: expected a dataclass instance or a preset name, got {type(conf).__name__}")
    if not overrides:
        return conf
    names = {f.name for f in dataclasses.fields(conf)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise ValueError(f"unknown {kind} setting(s) {bad}; expected some of {sorted(names)}")
    return dataclasses.replace(conf, **overrides)  # type: ignore[type-var]
