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


def _aliases(code: list[str]) -> dict[str, str]:
    """``{alias: module name}`` of the experiment modules the import cell brings in."""
    aliases = {}
    for m in re.finditer(r"from dynlcd\.experiments import ([\w ,]+)", code[0]):
        for part in m.group(1).split(","):
            name, _, alias = part.strip().partition(" as ")
            aliases[alias or name] = name
    return aliases


def _defaults(code: list[str]) -> dict:
    out: dict = {}
    exec(code[1], {}, out)  # the parameters cell: assignments of literals only (test_notebooks checks)
    return out


def selectors(code: list[str], profile: dict | None = None) -> dict[str, str]:
    """``{selector parameter: "experiment module[.attribute]"}`` of a notebook's code cells (imports first, parameters second).

    A selector is a parameter whose value names a preset of an imported
    experiment module's ``confs`` (or ``<name>_confs``) and that the page
    passes to that module: ``resolve_conf(<p>, <module>.confs, ...)``,
    ``<module>.main(<p>, ...)``, ``<module>.conf_for(<p>, ...)`` or any call of
    the module with ``<p>`` among its arguments (``table3.run([a, b])``).
    """
    aliases = _aliases(code)
    defaults = _defaults(code)
    params = re.findall(r"^(\w+)\s*=", code[1], re.M)
    body = "\n".join(code[2:])
    out = {}
    for sel in params:
        value = (profile or {}).get(sel, defaults.get(sel))
        if not isinstance(value, str):
            continue
        pat = (rf"resolve_conf\(\s*{sel}\s*,\s*(\w+)\.confs|(\w+)\.(?:main|conf_for)\(\s*{sel}\b"
               rf"|\b{sel}\b[^\n]*?\b(\w+)\.confs\b|\b(\w+)\.(\w+)\((?:[^()\n]|\([^()\n]*\))*?\b{sel}\b")
        for m in re.finditer(pat, body):
            alias = next(g for g in m.groups()[:4] if g)
            if alias not in aliases:
                continue
            module = "dynlcd.experiments." + aliases[alias]
            mod = importlib.import_module(module)
            fn = m.group(5)  # bd.ground(bd_ground) reads ground_confs
            named = ([f"{fn}_confs"] if fn and hasattr(mod, f"{fn}_confs") else []) + ["confs"]
            attr = next((a for a in named if value in getattr(mod, a)), None)
            if attr is not None or sel.endswith("_conf"):
                out[sel] = module + ("" if attr in (None, "confs") else "." + attr)
                break
    return out


#: Notebooks that select no experiment preset, and why (every other notebook must select one).
NO_EXPERIMENT_PRESET = {
    "00_quickstart": "calls the library directly (a pipeline preset by name, quick_config)",
    "29_run_and_eval": "runs the command line (dynlcd run --config)",
    "90_scorecard": "reads the executed notebooks",
    "91_parameters": "lists the profiles' parameters",
}


def _fields(conf) -> dict:
    return {f.name: getattr(conf, f.name) for f in dataclasses.fields(conf)}


def profile_problems(profile_name: str, profile: dict, notebook: str, code: list[str]) -> list[str]:
    """What a profile restates or overrides outside the rules above, for one notebook."""
    declared = set(re.findall(r"^(\w+)\s*=", code[1], re.M))
    defaults = _defaults(code)
    problems = []
    sels = selectors(code, profile)
    for sel, target in sels.items():
        module, attr = (target.rsplit(".", 1) if target.rsplit(".", 1)[1].endswith("_confs") else (target, "confs"))
        confs = getattr(importlib.import_module(module), attr)
        name = profile.get(sel, defaults.get(sel))
        if name not in confs:
            problems.append(f"{notebook}: {sel}={name!r} names no preset of {module}.{attr} ({sorted(confs)})")
            continue
        preset = _fields(confs[name])
        # <prefix>_conf selects; a selector named otherwise (lcd_table3) shares the page's prefix (lcd_)
        prefix = sel[: -len("_conf")] if sel.endswith("_conf") else sel.split("_", 1)[0]
        for key in sorted(declared):  # a parameter beside the selector restates the conf, in a profile or not
            if key not in sels and key.startswith(prefix + "_") and key[len(prefix) + 1:] in preset:
                problems.append(f"{notebook}: parameter {key!r} restates {module}.{attr}[{name!r}]."
                                f"{key[len(prefix) + 1:]} outside {sel}; put it in {prefix}_overrides")
        overrides = profile.get(prefix + "_overrides") or {}
        if overrides and profile_name == "full":
            problems.append(f"{notebook}: the full profile runs {module}.{attr}[{name!r}] as it is; got overrides {overrides}")
        for field, value in overrides.items():
            if field not in preset:
                problems.append(f"{notebook}: {prefix}_overrides.{field}: not a field of {module}.Conf")
            elif _same(value, preset[field]):
                problems.append(f"{notebook}: {prefix}_overrides.{field}={value!r} duplicates "
                                f"{module}.{attr}[{name!r}].{field}")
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
    # selectors not named <prefix>_conf, and a module's second set of presets
    assert found["28_seed001_tables"]["lcd_table3_low"] == "dynlcd.experiments.table3"
    assert found["28a_baseline_diagnosis"]["bd_ground"] == "dynlcd.experiments.baseline_diagnosis.ground_confs"
    assert sum(bool(v) for v in found.values()) >= 20


def test_every_notebook_selects_a_preset_or_says_why_not():
    found = {nb.stem: selectors(_code(nb)) for nb in NOTEBOOKS}
    assert sorted(n for n, s in found.items() if not s) == sorted(NO_EXPERIMENT_PRESET)


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_every_selector_is_named_in_the_profiles(profile):
    # the book and CI say which preset each page runs, not the notebook's default
    missing = [f"{nb.stem}: {sel}" for nb in NOTEBOOKS for sel in selectors(_code(nb)) if sel not in PROFILES[profile]]
    assert not missing, f"selectors the {profile} profile leaves to the notebook's default: {missing}"


def test_a_restated_preset_fails():
    # page 41 as it was: the selector, and the preset's fields restated beside it
    from dynlcd.experiments import metric_readings

    code = ["from dynlcd.experiments import resolve_conf\nfrom dynlcd.experiments import metric_readings as exp\n",
            'metrics_conf = "smoke"\nmetrics_overrides = {}\n',
            "conf = resolve_conf(metrics_conf, exp.confs, **metrics_overrides)\n"]
    restated = [code[0], code[1] + "metrics_frames = 1500\n", code[2]]
    full = metric_readings.confs["full"]
    assert profile_problems("full", {"metrics_conf": "full"}, "nb", code) == []
    assert "restates" in profile_problems("full", {"metrics_conf": "full", "metrics_frames": full.frames}, "nb",
                                          restated)[0]
    # a field restated as a parameter of the notebook, not in a profile (the former page 11)
    assert "restates" in profile_problems("full", {"metrics_conf": "full"}, "nb", restated)[0]
    smoke = metric_readings.confs["smoke"]
    assert "duplicates" in profile_problems("smoke", {"metrics_overrides": {"frames": smoke.frames}}, "nb", code)[0]
    assert profile_problems("smoke", {"metrics_overrides": {"frames": smoke.frames + 1}}, "nb", code) == []
    assert "as it is" in profile_problems("full", {"metrics_conf": "full", "metrics_overrides": {"frames": 7}},
                                          "nb", code)[0]
    assert "not a field" in profile_problems("smoke", {"metrics_overrides": {"frame": 7}}, "nb", code)[0]
    assert "names no preset" in profile_problems("smoke", {"metrics_conf": "fast"}, "nb", code)[0]
    # a selector not named <prefix>_conf shares the page's prefix
    other = ["from dynlcd.experiments import metric_readings\n", 'mr_readings = "full"\nmr_frames = 3\n',
             "res = metric_readings.main(mr_readings)\n"]
    assert "restates dynlcd.experiments.metric_readings.confs['full'].frames" in profile_problems("full", {}, "nb", other)[0]


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_profiles_name_presets_and_override_only_what_differs(profile):
    problems = [p for nb in NOTEBOOKS for p in profile_problems(profile, PROFILES[profile], nb.stem, _code(nb))]
    assert not problems, "\n".join(problems)
