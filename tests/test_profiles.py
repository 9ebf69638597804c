"""Notebook profiles name a preset and override only what differs (book/conventions.md, "Notebook profiles").

A notebook selects an experiment's preset with a ``<prefix>_conf`` parameter
(``resolve_conf(<prefix>_conf, <module>.confs, **<prefix>_overrides)``,
``<module>.main(<prefix>_conf, ...)`` or ``<module>.conf_for(<prefix>_conf, ...)``).
The ``full`` profile runs the presets as they are; ``smoke`` may change a
preset's fields, in ``<prefix>_overrides`` only, and only to a value that
differs from the preset's. A profile key ``<prefix>_<field>`` beside the
selector would restate the conf outside it: editing the conf would then
change nothing in the book (the former page 41).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
PROFILES = {p.stem: yaml.safe_load(p.read_text()) or {} for p in sorted((ROOT / "notebooks" / "params").glob("*.yml"))}


def _code(path: Path) -> list[str]:
    nb = json.loads(path.read_text())
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def selectors(code: list[str]) -> dict[str, str]:
    """``{selector parameter: experiment module}`` of a notebook's code cells (imports first, parameters second)."""
    aliases = {}
    for m in re.finditer(r"from dynlcd\.experiments import ([\w ,]+)", code[0]):
        for part in m.group(1).split(","):
            name, _, alias = part.strip().partition(" as ")
            aliases[alias or name] = name
    params = set(re.findall(r"^(\w+_conf)\s*=", code[1], re.M))
    body = "\n".join(code[2:])
    out = {}
    for sel in params:
        pat = (rf"resolve_conf\(\s*{sel}\s*,\s*(\w+)\.confs|(\w+)\.(?:main|conf_for)\(\s*{sel}\b"
               rf"|\b{sel}\b[^\n]*?\b(\w+)\.confs\b")
        for m in re.finditer(pat, body):
            alias = next(g for g in m.groups() if g)
            if alias in aliases:
                out[sel] = "dynlcd.experiments." + aliases[alias]
                break
    return out


def _fields(conf) -> dict:
    return {f.name: getattr(conf, f.name) for f in dataclasses.fields(conf)}


def profile_problems(profile_name: str, profile: dict, notebook: str, code: list[str]) -> list[str]:
    """What a profile restates or overrides outside the rules above, for one notebook."""
    declared = set(re.findall(r"^(\w+)\s*=", code[1], re.M))
    defaults: dict = {}
    exec(code[1], {}, defaults)  # the parameters cell: assignments of literals only (test_notebooks checks)
    problems = []
    for sel, module in selectors(code).items():
        mod = importlib.import_module(module)
        name = profile.get(sel, defaults.get(sel))
        if name not in mod.confs:
            problems.append(f"{notebook}: {sel}={name!r} names no preset of {module} ({sorted(mod.confs)})")
            continue
        preset = _fields(mod.confs[name])
        prefix = sel[: -len("_conf")]
        for key in sorted(declared & set(profile)):
            if key != sel and key.startswith(prefix + "_") and key[len(prefix) + 1:] in preset:
                problems.append(f"{notebook}: profile key {key!r} restates {module}.confs[{name!r}]."
                                f"{key[len(prefix) + 1:]} outside {sel}; put it in {prefix}_overrides")
        overrides = profile.get(prefix + "_overrides") or {}
        if overrides and profile_name == "full":
            problems.append(f"{notebook}: the full profile runs {module}.confs[{name!r}] as it is; got overrides {overrides}")
        for field, value in overrides.items():
            if field not in preset:
                problems.append(f"{notebook}: {prefix}_overrides.{field}: not a field of {module}.Conf")
            elif _same(value, preset[field]):
                problems.append(f"{notebook}: {prefix}_overrides.{field}={value!r} duplicates "
                                f"{module}.confs[{name!r}].{field}")
    return problems


def _same(a, b) -> bool:
    """Equal values, a YAML list equal to a conf's tuple."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return a == b


def test_selectors_are_found():
    found = {nb.stem: selectors(_code(nb)) for nb in NOTEBOOKS}
    assert found["41_partition_table1"] == {"fp_conf": "dynlcd.experiments.table1",
                                            "gal_bayes_conf": "dynlcd.experiments.gallery_bayes"}
    assert found["12_metrics"] == {"metrics_conf": "dynlcd.experiments.metric_readings"}
    assert sum(bool(v) for v in found.values()) >= 10


def test_a_restated_preset_fails():
    # page 41 as it was: the selector, and the preset's fields restated beside it
    from dynlcd.experiments import metric_readings

    code = ["from dynlcd.experiments import resolve_conf\nfrom dynlcd.experiments import metric_readings as exp\n",
            'metrics_conf = "smoke"\nmetrics_overrides = {}\nmetrics_frames = 1500\n',
            "conf = resolve_conf(metrics_conf, exp.confs, **metrics_overrides)\n"]
    full = metric_readings.confs["full"]
    assert profile_problems("full", {"metrics_conf": "full"}, "nb", code) == []
    assert "restates" in profile_problems("full", {"metrics_conf": "full", "metrics_frames": full.frames}, "nb", code)[0]
    smoke = metric_readings.confs["smoke"]
    assert "duplicates" in profile_problems("smoke", {"metrics_overrides": {"frames": smoke.frames}}, "nb", code)[0]
    assert profile_problems("smoke", {"metrics_overrides": {"frames": smoke.frames + 1}}, "nb", code) == []
    assert "as it is" in profile_problems("full", {"metrics_conf": "full", "metrics_overrides": {"frames": 7}},
                                          "nb", code)[0]
    assert "not a field" in profile_problems("smoke", {"metrics_overrides": {"frame": 7}}, "nb", code)[0]
    assert "names no preset" in profile_problems("smoke", {"metrics_conf": "fast"}, "nb", code)[0]


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_profiles_name_presets_and_override_only_what_differs(profile):
    problems = [p for nb in NOTEBOOKS for p in profile_problems(profile, PROFILES[profile], nb.stem, _code(nb))]
    assert not problems, "\n".join(problems)
