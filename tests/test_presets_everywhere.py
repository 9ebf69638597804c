"""One configuration mechanism (book/conventions.md, "One configuration mechanism").

Every named configuration in ``dynlcd`` and ``data_synth`` (an experiment's
``confs``, a library ``*_PRESETS``, ``data_synth.presets.PRESETS``) is a
:class:`dynlcd._presets.Presets` of frozen dataclasses, and no module keeps
named configurations in a plain dict beside it.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from collections.abc import Mapping

import pytest

import data_synth
import dynlcd
from dynlcd._presets import Presets


def _modules(package) -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")
                  if not m.name.split(".")[-1].startswith("__"))


MODULES = _modules(dynlcd) + _modules(data_synth)


def _named_configs(name: str):
    """``(attribute, value)`` of a module's preset-like names: ``confs``, ``*_confs``, ``PRESETS``, ``*_PRESETS``."""
    mod = importlib.import_module(name)
    for attr, value in vars(mod).items():
        if attr in ("confs", "PRESETS") or attr.endswith(("_confs", "_PRESETS")):
            if isinstance(value, Mapping) or not callable(value):  # a function named *_confs builds confs
                yield attr, value


def _frozen(value) -> bool:
    if not dataclasses.is_dataclass(value) or isinstance(value, type):
        return False
    if not value.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        return False
    return all(_frozen(v) for f in dataclasses.fields(value)
               if dataclasses.is_dataclass(v := getattr(value, f.name)) and not isinstance(v, type))


def problems_of(module: str, attr: str, value) -> list[str]:
    """Why ``module.attr`` is not a Presets of frozen dataclasses (empty when it is)."""
    if not isinstance(value, Presets):
        return [f"{module}.{attr}: expected a dynlcd._presets.Presets, got {type(value).__name__}"]
    return [f"{module}.{attr}[{k!r}]: expected a frozen dataclass, got {type(v).__name__}"
            for k, v in value.items() if not _frozen(v)]


def _plain_dicts_of_confs(name: str) -> list[str]:
    """Module-level plain dicts whose values are all dataclass configs: presets kept outside a Presets."""
    mod = importlib.import_module(name)
    out = []
    for attr, value in vars(mod).items():
        if (isinstance(value, dict) and len(value) >= 2 and all(isinstance(k, str) for k in value)
                and all(dataclasses.is_dataclass(v) and not isinstance(v, type) for v in value.values())):
            out.append(f"{name}.{attr}: a plain dict of {type(next(iter(value.values()))).__name__}")
    return out


def test_the_walk_sees_the_experiments_and_data_synth():
    found = {f"{m}.{a}" for m in MODULES for a, _ in _named_configs(m)}
    assert {"dynlcd.experiments.table3.confs", "dynlcd.experiments.roms_solver.confs",
            "dynlcd.experiments.baseline_diagnosis.ground_confs", "data_synth.presets.PRESETS",
            "dynlcd.pipeline.config.PIPELINE_PRESETS"} <= found
    assert len([f for f in found if f.startswith("dynlcd.experiments.")]) >= 30


@pytest.mark.parametrize("module", MODULES)
def test_named_configs_are_presets_of_frozen_dataclasses(module):
    problems = [p for a, v in _named_configs(module) for p in problems_of(module, a, v)]
    problems += _plain_dicts_of_confs(module)
    assert not problems, "\n".join(problems)


def test_every_experiment_with_a_main_names_its_confs():
    missing = [m for m in MODULES if m.startswith("dynlcd.experiments.")
               and hasattr(importlib.import_module(m), "main") and not hasattr(importlib.import_module(m), "confs")]
    assert not missing, f"experiment modules without named confs: {missing}"


def test_the_check_fails_on_a_plain_dict_and_on_a_mutable_conf():
    @dataclasses.dataclass(frozen=True)
    class Frozen:
        k: int = 1

    @dataclasses.dataclass
    class Mutable:
        k: int = 1

    @dataclasses.dataclass(frozen=True)
    class Holder:
        inner: Mutable = dataclasses.field(default_factory=Mutable)

    assert problems_of("m", "confs", Presets("demo", {"a": Frozen()})) == []
    assert "expected a dynlcd._presets.Presets, got dict" in problems_of("m", "confs", {"a": Frozen()})[0]
    assert "expected a frozen dataclass, got Mutable" in problems_of("m", "confs", Presets("demo", {"a": Mutable()}))[0]
    assert "got Holder" in problems_of("m", "confs", Presets("demo", {"a": Holder()}))[0]
