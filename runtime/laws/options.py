"""The ``[controller]`` fields of the laws beyond the paper's (:mod:`.dls`): one table, read
by the scenario (key check and validation when the file is loaded, before any work) and by the
laws (defaults per law). A field the scenario does not give takes the law's default."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["LAW_FIELDS", "ESTIMATORS", "MATRICES", "GAUGES", "ALL_RECORDED", "validate"]

MATRICES = ("Pi", "L")
ESTIMATORS = ("frozen", "paper", "prediction", "history")
GAUGES = ("none", "norm")
ALL_RECORDED = "all"       # history_s: record for the whole run


@dataclass(frozen=True)
class LawField:
    """One field: a number (``cond`` ">0" or ">=0"; ``words`` also accepted) or a choice."""
    what: str
    cond: str = ""
    choices: tuple[str, ...] = ()
    words: tuple[str, ...] = ()


LAW_FIELDS: dict[str, LawField] = {
    "dls_gain": LawField("gain k of the damped least-squares step (1/s)", ">0"),
    "mu": LawField("damping μ of (MᵀM + μI)", ">=0"),
    "matrix": LawField("M of the step: Π̂ (eq. 57) or the image Jacobian L(Θ̂)J_r",
                       choices=MATRICES),
    "estimator": LawField("how Θ̂ moves", choices=ESTIMATORS),
    "gauge": LawField("scale gauge of Θ̂: none, or |Θ̂| kept at |Θ̂(0)|", choices=GAUGES),
    "history_gain": LawField("gain γ_h of the continuous recorded-data term (0: off)", ">=0"),
    "history_s": LawField("recording window (s) of the history estimator, at whose end Θ̂ "
                          "jumps to the recorded-data estimate", ">0", words=(ALL_RECORDED,)),
    "excitation_amplitude": LawField("amplitude (rad) of the excitation motion", ">=0"),
    "excitation_s": LawField("duration (s) of the excitation phase", ">=0"),
    "switch_px": LawField("RMS error (px) above which the transpose law −kΠ̂ᵀe acts (0: never)",
                          ">=0"),
}


def _error(field: str, message: str) -> Exception:
    from vsgen.runtime.scenario.fields import ScenarioError  # noqa: PLC0415 (imports the laws)
    return ScenarioError(f"controller.{field}", message)


def _one(name: str, value: Any) -> Any:
    spec = LAW_FIELDS[name]
    if spec.choices:
        if not isinstance(value, str) or value not in spec.choices:
            raise _error(name, f"({spec.what}) must be one of "
                               f"{', '.join(map(repr, spec.choices))}, got {value!r}")
        return value
    if isinstance(value, str) and value in spec.words:
        return value
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    allowed = {">0": "a positive number", ">=0": "a number >= 0"}[spec.cond]
    allowed += "".join(f' or "{w}"' for w in spec.words)
    if not number or not math.isfinite(value) or value < 0 or (spec.cond == ">0" and value == 0):
        raise _error(name, f"({spec.what}) must be {allowed}, got {value!r}")
    return float(value)


def validate(table: Mapping[str, Any], horizon: float | None = None) -> dict[str, Any]:
    """The laws' fields given in a ``[controller]`` table, checked (ScenarioError naming the
    field and what is allowed); ``horizon``: the run's T, which the excitation must end before."""
    out = {name: _one(name, table[name]) for name in LAW_FIELDS if name in table}
    check_excitation(out, horizon)
    return out


def check_excitation(options: Mapping[str, Any], horizon: float | None) -> None:
    """An excitation needs a duration that ends inside the run (fields not given: not checked;
    the laws check their merged fields again)."""
    amp, dur = options.get("excitation_amplitude", 0.0), options.get("excitation_s")
    if amp > 0 and dur == 0:
        raise _error("excitation_s", "must be > 0 when excitation_amplitude is given "
                                     f"(amplitude {amp} rad), got 0")
    if horizon is not None and amp > 0 and dur is not None and dur >= horizon:
        raise _error("excitation_s", f"must end before the run does (integrator.T = {horizon} s), "
                                     f"got {dur}")
