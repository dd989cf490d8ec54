"""Dotted-name overrides of a scenario (``--set controller.k=2e-4``), re-validated whole."""
from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from vsgen.runtime.model.robots import ARMS
from vsgen.runtime.scenario.arm import SOURCES
from vsgen.runtime.scenario.fields import _ALTERNATIVES, _KEYS, ScenarioError, _plain, _unknown
from vsgen.runtime.scenario.scenario import Scenario, from_input
from vsgen.runtime.scenario.sources import _resolved_to_input

_VECTOR_DEFAULTS = {"estimate.p_c_offset": [0.0] * 3, "estimate.x_p_offset": [0.0] * 3}


def _set(d: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    table, i = "", 0
    node: Any = d
    while i < len(parts) and (table + "." + parts[i]).strip(".") in _KEYS:  # walk tables
        key = parts[i]
        path = (table + "." + key).strip(".")
        if i == len(parts) - 1:
            break
        if path in ("robot.dh", "robot.mdh") and key not in node:
            _builtin_as_table(node, key, dotted)
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node, table, i = node[key], path, i + 1
    key = parts[i]
    if key not in _KEYS[table]:
        raise ScenarioError(dotted, _unknown(key, table))
    field = (table + "." + key).strip(".")
    idx = parts[i + 1:]
    if idx and not all(p.isdigit() for p in idx):
        raise ScenarioError(dotted, f"'{field}' has no sub-field {'.'.join(idx)!r} "
                                    "(only list indices such as 'start.q0.2' are allowed)")
    if not idx:
        if value is None:
            node.pop(key, None)
            return
        for alts in _ALTERNATIVES.get(table, []):  # setting one alternative drops the others
            for group in alts:
                if key in group:
                    for other in alts:  # a robot table or urdf keeps the name as its label
                        if other is not group and not (table == "robot" and other == ("name",)):
                            for k in other:
                                node.pop(k, None)
        node[key] = value
        return
    if key not in node and field in _VECTOR_DEFAULTS:
        node[key] = list(_VECTOR_DEFAULTS[field])
    if key == "offset" and key not in node and isinstance(node.get("a"), list):
        node[key] = [0.0] * len(node["a"])   # a robot table's joint offsets default to zeros
    target = node.get(key)
    for n, p in enumerate(idx):
        j = int(p)
        if not isinstance(target, list) or j >= len(target):
            raise ScenarioError(dotted, f"index {j} out of range for '{field}' "
                                        f"(value {node.get(key)!r})")
        if n == len(idx) - 1:
            target[j] = value
        else:
            target = target[j]


def _builtin_as_table(rob: dict[str, Any], key: str, dotted: str) -> None:
    """Write a built-in arm out as its ``dh``/``mdh`` table (with its base, tool and limits),
    so that an override can change one entry of it."""
    arm = ARMS.get(str(rob.get("name", "puma560")).lower())
    if arm is None or any(k in rob for k in SOURCES) or arm.modified != (key == "mdh"):
        kind = "modified" if key == "mdh" else "standard"
        raise ScenarioError(dotted, f"no {key} table to modify (the robot is not a built-in "
                                    f"{kind}-DH arm)")
    rob[key] = {k: getattr(arm, k).tolist() for k in _KEYS[f"robot.{key}"]}
    rob.setdefault("base", arm.base.tolist())
    rob.setdefault("tool", arm.tool.tolist())
    if arm.qlim is not None and not any(k in rob for k in ("qlim", "q_min", "q_max")):
        rob["qlim"] = arm.qlim.tolist()


def with_overrides(base: Scenario | Mapping[str, Any], overrides: Mapping[str, Any],
                   check: bool = True) -> Scenario:
    """Apply dotted-name overrides to the INPUT form of ``base`` and re-validate everything.

    ``base`` is a Scenario (its ``inputs`` are used), an input-form dict or a resolved dict.
    """
    if isinstance(base, Scenario):
        d = copy.deepcopy(base.inputs)
    else:
        b = _plain(base)
        d = _resolved_to_input(b) if isinstance(b, dict) and "truth" in b else copy.deepcopy(b)
    for name, value in overrides.items():
        if not isinstance(name, str) or not name:
            raise ScenarioError(str(name), "override names must be dotted strings")
        _set(d, name, copy.deepcopy(_plain(value)))
    return from_input(d, check)


def replace(scenario: Scenario, check: bool = True, **overrides: Any) -> Scenario:
    """Keyword form of with_overrides: ``replace(s, controller__k=4e-4)`` ("__" means ".")."""
    return with_overrides(scenario, {k.replace("__", "."): v for k, v in overrides.items()}, check)
