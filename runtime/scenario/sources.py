"""Scenario sources: the resolved form (scenario.json) back to the input form, files, the
built-in cases."""
from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from vsgen.runtime.scenario.fields import ScenarioError, _is_num, _plain
from vsgen.runtime.scenario.scenario import BUILTIN, UNLIMITED, Scenario, from_input

_RESOLVED_KEYS = ("name", "description", "configuration", "robot", "camera", "truth",
                  "estimate", "q0", "q_d", "p_d", "controller", "integrator", "sensing")


def _resolved_to_input(d: Mapping[str, Any]) -> dict[str, Any]:
    # "run" records how a run was made (backend, controller, version): not part of the scenario
    for k in d:
        if k == "run":
            continue
        if k not in _RESOLVED_KEYS:
            raise ScenarioError(k, f"unknown key in a resolved scenario; allowed keys: "
                                   f"{', '.join(_RESOLVED_KEYS)}")
    t = d.get("truth")
    if not isinstance(t, Mapping):
        raise ScenarioError("truth", "missing or not a table")
    for k in t:
        if k not in ("A_bar", "R_c", "p_c", "x_p"):
            raise ScenarioError(f"truth.{k}", "unknown key; allowed keys in truth: "
                                              "A_bar, R_c, p_c, x_p")
    cam = dict(d.get("camera") or {})
    out: dict[str, Any] = {k: d[k] for k in ("name", "description", "configuration") if k in d}
    out["robot"] = d.get("robot", {"name": "puma560"})
    out["camera"] = {**cam, **{k: t[k] for k in ("A_bar", "R_c", "p_c") if k in t}}
    out["points"] = {"x_p": t.get("x_p")}
    out["estimate"] = dict(d.get("estimate") or {})
    out["start"] = {"q0": d.get("q0")}
    out["goal"] = {k: d[k] for k in ("q_d", "p_d") if d.get(k) is not None}
    for k in ("controller", "integrator"):
        if k in d:
            out[k] = d[k]
    for table, values in (d.get("sensing") or {}).items():   # the sensing model's input tables
        out[table] = {**(out.get(table) or {}), **values}
    ctl = out.get("controller")
    if isinstance(ctl, Mapping) and _is_num(ctl.get("u_max")) and ctl["u_max"] == 0:
        out["controller"] = {**ctl, "u_max": UNLIMITED}   # runs written when 0 meant "no limit"
    return out


def from_dict(d: Mapping[str, Any], check: bool = True) -> Scenario:
    """Build a Scenario from the RESOLVED form (``to_dict``); an INPUT-form dict also works."""
    d = _plain(d)
    if not isinstance(d, dict):
        raise ScenarioError("file", f"a scenario must be a table, got {type(d).__name__}")
    return from_input(_resolved_to_input(d) if "truth" in d else d, check)


def builtin_toml(name: str) -> str:
    """The shipped TOML text of a built-in scenario ("S1", "S2", case-insensitive)."""
    key = str(name).upper()
    if key not in BUILTIN:
        raise ScenarioError("file", f"unknown built-in scenario {name!r}; built-in: "
                                    f"{', '.join(BUILTIN)}")
    return resources.files("vsgen.runtime.scenario").joinpath("builtin", f"{key}.toml").read_text()


def builtin_descriptions() -> dict[str, str]:
    """Each built-in case's one-line description (its ``description`` key)."""
    return {name: str(tomllib.loads(builtin_toml(name)).get("description", "")) for name in BUILTIN}


def load(source: str | os.PathLike[str] | Mapping[str, Any], check: bool = True) -> Scenario:
    """Load a built-in name, a .toml (input form) or .json (resolved form) file, or a dict."""
    if isinstance(source, Mapping):
        return from_dict(source, check)
    path = Path(source)
    if isinstance(source, str) and source.upper() in BUILTIN and not path.exists():
        return from_input(tomllib.loads(builtin_toml(source)), check)
    if not path.is_file():
        raise ScenarioError("file", f"no such scenario file {str(path)!r} (built-in scenarios: "
                                    f"{', '.join(BUILTIN)})")
    suffix = path.suffix.lower()
    try:
        text = path.read_text(encoding="utf-8")
        if suffix == ".toml":
            data = tomllib.loads(text)
        elif suffix == ".json":
            data = json.loads(text)
        else:
            raise ScenarioError("file", f"{str(path)!r}: must end in .toml or .json")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError("file", f"{str(path)!r} is not valid {suffix[1:].upper()}: {e}") from None
    try:
        return from_dict(data, check) if suffix == ".json" else \
            from_input(data, check, base_dir=path.resolve().parent)
    except ScenarioError as e:
        raise ScenarioError(e.field, f"{e.detail} (in {str(path)!r})") from None


