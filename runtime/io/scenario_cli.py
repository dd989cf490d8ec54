"""``vsgen scenario new``: write a commented scenario TOML for any arm, target placed in front
of its camera (:mod:`vsgen.runtime.scenario.builder` says how).

    vsgen scenario new --robot ur5 --configuration camera_in_hand \\
        --q-d 0.3,-1.3,1.6,-1.9,-1.4,0.3 --points 4 --size 0.1 --distance 0.5 > case.toml

Bad options: one line ``vsgen scenario new: --OPTION: message`` on stderr, exit 2.
"""
from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any, TextIO

from vsgen.runtime.io.cli_args import ArgumentError, Parser, asks_help
from vsgen.runtime.model.camera import CONFIGURATIONS
from vsgen.runtime.scenario.builder import DEFAULTS, REFERENCE, new_input
from vsgen.runtime.scenario.fields import ScenarioError
from vsgen.runtime.scenario.toml_text import to_toml

__all__ = ["new_main"]

# builder parameter (the error's field) -> the option that sets it
_OPTIONS = {"robot": "--robot", "q_d": "--q-d", "points": "--points", "size": "--size",
            "distance": "--distance", "tilt_deg": "--tilt-deg", "spin_deg": "--spin-deg",
            "marker_offset": "--marker-offset", "start_offset": "--start-offset",
            "configuration": "--configuration", "name": "--name",
            # checks of the finished scenario: the start q0 = q_d + offset, the goal image
            "start.q0": "--start-offset", "goal": "--size/--distance"}






def _parser() -> Parser:
    c, f = DEFAULTS["camera_in_hand"], DEFAULTS["fixed_camera"]
    p = Parser(prog="vsgen scenario new", description="Print a new scenario (TOML) for any "
                "arm: the target is placed in front of the camera at q_d as in the reference "
                "scenarios (S1 camera in hand, S2 fixed camera), whose camera, wrong "
                "calibration, controller and integrator are the defaults.")
    p.add_argument("--robot", required=True, help="puma560, ur5, panda, or rtb:<Model> (a "
                   "roboticstoolbox DH model, the robots extra)")
    p.add_argument("--configuration", choices=CONFIGURATIONS, default="camera_in_hand")
    p.add_argument("--q-d", required=True, metavar="Q1,Q2,...",
                   help="goal joint angles (rad), comma-separated, one per joint")
    p.add_argument("--points", type=int, default=4, help="number of points N >= 4 (default 4)")
    p.add_argument("--size", type=float, default=0.1, help="side of the square target (m)")
    p.add_argument("--distance", type=float, default=None, help="target to camera along the "
                   f"optical axis (m; default {c['distance']} in hand, {f['distance']} fixed)")
    p.add_argument("--tilt-deg", type=float, default=None, help="target plane (camera in hand) "
                   f"or camera (fixed) turned about x (default {c['tilt_deg']:g})")
    p.add_argument("--spin-deg", type=float, default=None, help="then about z (default "
                   f"{c['spin_deg']:g} in hand, {f['spin_deg']:g} fixed)")
    p.add_argument("--marker-offset", type=float, default=0.05,
                   help="fixed camera: the marker's distance in front of the flange (m)")
    p.add_argument("--start-offset", default=None, metavar="D1,D2,...",
                   help="q0 - q_d (rad), one per joint (default: the reference scenario's, "
                        "0.05 for joints past the sixth)")
    p.add_argument("--camera", action="append", default=[], metavar="KEY=VALUE",
                   help="a [camera] key of the true camera, e.g. fku=600 or p_c=[0,0,-0.05] "
                        "(VALUE is JSON); repeatable")
    p.add_argument("--estimate", action="append", default=[], metavar="KEY=VALUE",
                   help="an [estimate] key of the wrong calibration, e.g. fku_scale=1.1; "
                        "repeatable")
    p.add_argument("--name", default=None, help="scenario name (default ROBOT-CONFIGURATION)")
    return p


def _floats(text: str | None, option: str) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ArgumentError(f"{option}: expected comma-separated numbers, got {text!r}") from None


def _pairs(items: Sequence[str], option: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ArgumentError(f"{option}: expected KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw.strip()
    return out


def _comments(d: dict[str, Any], argv: Sequence[str]) -> dict[str, str]:
    ref = REFERENCE[d["configuration"]]
    where = ("with the camera at q_d: see 'vsgen scenario new --help' and docs/scenarios.md"
             if d["configuration"] == "camera_in_hand" else
             "on the flange (end-effector frame); the camera looks at them from --distance")
    return {"camera": f"the true camera (intrinsics from {ref})",
            "points": f"target points, {where}",
            "estimate": f"the wrong calibration Theta_hat(0) is built from (as {ref})",
            "start": "q0 = q_d + start offset", "goal": "goal joint angles (rad)"}


def new_main(argv: Sequence[str] | None = None, stdout: TextIO | None = None,
             stderr: TextIO | None = None) -> int:
    """``vsgen scenario new``; returns the exit code (0, or 2 for a bad option)."""
    out, err = stdout or sys.stdout, stderr or sys.stderr
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    if asks_help(argv):
        out.write(parser.format_help())
        return 0
    try:
        a = parser.parse_args(argv)
        d = new_input(a.robot, _floats(a.q_d, "--q-d") or [], configuration=a.configuration,
                      points=a.points, size=a.size, distance=a.distance, tilt_deg=a.tilt_deg,
                      spin_deg=a.spin_deg, marker_offset=a.marker_offset,
                      start_offset=_floats(a.start_offset, "--start-offset"),
                      camera=_pairs(a.camera, "--camera"),
                      estimate=_pairs(a.estimate, "--estimate"), name=a.name)
    except ArgumentError as e:
        err.write(f"vsgen scenario new: {e}\n")
        return 2
    except ScenarioError as e:
        head = e.field.split(".")[0]
        option = _OPTIONS.get(e.field) or ("--robot" if head == "robot" else
                                          f"--{head}" if head in ("camera", "estimate") else
                                          e.field)
        err.write(f"vsgen scenario new: {option}: {e.detail}\n")
        return 2
    header = ("Made by: vsgen scenario new " + " ".join(argv) + "\n"
              "Conventions: metres, radians unless a key says _deg; pixels stacked "
              "[u1, v1, u2, v2, ...].")
    out.write(to_toml(d, _comments(d, argv), header))
    return 0
