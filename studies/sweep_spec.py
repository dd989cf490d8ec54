"""Campaign specifications of ``vsgen sweep``: distributions, sweep files, rows (numpy only).

A campaign is a base scenario, a campaign seed, a number of runs and an ordered table of
distributions over INPUT-form dotted fields (:func:`vsgen.runtime.scenario.with_overrides`).

Distributions (text form, also accepted as TOML tables ``{dist = "uniform", args = [0, 60]}``):

* ``uniform(low, high)``, ``normal(mean, std)``, ``loguniform(low, high)`` (0 < low),
  ``randint(low, high)`` (integers, both ends included), ``choice(a, b, ...)`` (numbers,
  true/false or bare/quoted strings), and a plain value (a constant, e.g. ``1e-4`` or ``[1, 1, 0]``).

Rows: run ``i`` has the seed ``SeedSequence(seed, spawn_key=(i,)).generate_state(1)[0]`` and its
values are drawn, in the table's order, from ``default_rng(run seed)``: a row is reproducible
from its seed alone and does not depend on the number of runs (``--runs 3`` then ``--runs 6``
repeat the first three rows exactly).

The default campaign (no ``--vary``) draws random starts around the goal and random calibration
errors of every kind of the estimate (:func:`default_distributions`).

Sweep file (TOML): top-level ``scenario``, ``runs``, ``seed``, ``backend``, ``T`` and a ``[vary]``
table of ``"dotted.field" = "dist(...)"``; command-line flags override the file.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.errors import FieldError
from vsgen.runtime import scenario as sc
from vsgen.runtime.scenario import Scenario, ScenarioError

__all__ = ["SweepError", "Dist", "parse_dist", "Campaign", "build_campaign", "row_seed",
           "sample_values", "default_distributions", "load_sweep_file", "SPEC_VERSION"]

SPEC_VERSION = 1
KINDS = ("uniform", "normal", "loguniform", "randint", "choice", "const")
FILE_KEYS = ("scenario", "runs", "seed", "backend", "T", "vary")


class SweepError(FieldError):
    """Invalid campaign; ``field`` names the offending sweep field, option or file key."""

    kind = "sweep"


# ---------------------------------------------------------------- distributions
def _literal(tok: str) -> Any:
    tok = tok.strip()
    if not tok:
        raise ValueError("empty argument")
    if len(tok) >= 2 and tok[0] == tok[-1] and tok[0] in "'\"":
        return tok[1:-1]
    low = tok.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return json.loads(tok)
    except json.JSONDecodeError:
        pass
    try:
        return float(tok)
    except ValueError:
        return tok


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return v if re.fullmatch(r"[A-Za-z_][\w.\-]*", v) else json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return json.dumps(v)


@dataclass(frozen=True)
class Dist:
    """One distribution: ``kind`` in KINDS and its arguments (checked by :func:`parse_dist`)."""
    kind: str
    args: tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        """True if every value it produces is a number (so it can be binned)."""
        vals = self.args if self.kind in ("choice", "const") else (0.0,)
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)

    def text(self) -> str:
        """Canonical text form, e.g. ``uniform(0.0, 60.0)`` (a constant: its JSON value)."""
        if self.kind == "const":
            return _fmt(self.args[0])
        return f"{self.kind}({', '.join(_fmt(a) for a in self.args)})"

    def sample(self, rng: np.random.Generator) -> Any:
        """One plain-Python value."""
        k, a = self.kind, self.args
        if k == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if k == "normal":
            return float(rng.normal(a[0], a[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if k == "randint":
            return int(rng.integers(a[0], a[1], endpoint=True))
        if k == "choice":
            return a[int(rng.integers(len(a)))]
        return a[0]


_CALL = re.compile(r"^\s*([A-Za-z_]\w*)\s*\((.*)\)\s*$", re.S)


def _split_args(body: str) -> list[str]:
    out, depth, cur, quote = [], 0, "", ""
    for ch in body:
        if quote:
            cur += ch
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote, cur = ch, cur + ch
        elif ch in "[(":
            depth, cur = depth + 1, cur + ch
        elif ch in "])":
            depth, cur = depth - 1, cur + ch
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip() or out:
        out.append(cur)
    return out


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def parse_dist(fieldname: str, spec: Any) -> Dist:
    """A checked Dist from its text (``"uniform(0, 60)"``), a table or a plain constant."""
    if isinstance(spec, Mapping):
        kind = spec.get("dist")
        args = spec.get("args", [])
        if not isinstance(kind, str) or not isinstance(args, list) or set(spec) - {"dist", "args"}:
            raise SweepError(fieldname, "a table distribution needs exactly dist = \"<kind>\" and "
                                        f"args = [...], got {dict(spec)!r}")
        return _checked(fieldname, kind, tuple(args))
    if isinstance(spec, str):
        m = _CALL.match(spec)
        if m and m.group(1) in KINDS:
            try:
                args = tuple(_literal(t) for t in _split_args(m.group(2)))
            except ValueError as e:
                raise SweepError(fieldname, f"cannot read {spec!r}: {e}") from None
            return _checked(fieldname, m.group(1), args)
        if m:
            raise SweepError(fieldname, f"unknown distribution {m.group(1)!r} in {spec!r}; allowed: "
                                        + ", ".join(k + "(...)" for k in KINDS[:-1])
                                        + " or a constant")
        return Dist("const", (_literal(spec),))
    return Dist("const", (spec,))


def _checked(fieldname: str, kind: str, a: tuple[Any, ...]) -> Dist:
    def bad(msg: str) -> SweepError:
        return SweepError(fieldname, f"{kind}{a!r}: {msg}")
    if kind not in KINDS:
        raise SweepError(fieldname, f"unknown distribution {kind!r}; allowed: {', '.join(KINDS)}")
    if kind in ("uniform", "normal", "loguniform", "randint"):
        if len(a) != 2 or not all(_finite(x) for x in a):
            raise bad("needs two finite numbers")
        a = tuple(float(x) for x in a) if kind != "randint" else a
        if kind == "uniform" and not a[0] <= a[1]:
            raise bad("needs low <= high")
        if kind == "normal" and not a[1] >= 0:
            raise bad("needs std >= 0")
        if kind == "loguniform" and not 0 < a[0] <= a[1]:
            raise bad("needs 0 < low <= high")
        if kind == "randint":
            if not all(float(x).is_integer() for x in a) or not a[0] <= a[1]:
                raise bad("needs two integers low <= high")
            a = (int(a[0]), int(a[1]))
    elif kind == "choice":
        if not a:
            raise bad("needs at least one value")
    elif len(a) != 1:
        raise bad("needs exactly one value")
    return Dist(kind, tuple(a))


# ---------------------------------------------------------------- rows
def row_seed(seed: int, index: int) -> int:
    """The seed of run ``index`` of a campaign with seed ``seed`` (a 32-bit integer)."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(int(index),))
               .generate_state(1, dtype=np.uint32)[0])


def sample_values(dists: Mapping[str, Dist], run_seed: int) -> dict[str, Any]:
    """The values of one row, drawn in the table's order from ``default_rng(run_seed)``."""
    rng = np.random.default_rng(int(run_seed))
    return {name: d.sample(rng) for name, d in dists.items()}


def default_distributions(base: Scenario) -> dict[str, Dist]:
    """Random starts and calibration errors around ``base`` (the default campaign).

    Start: each joint uniform in q_d ± |q0 − q_d| (at least ± 0.01 rad), or q0 ± 0.05 rad
    without a q_d. Estimate: f·k_u and f·k_v scales U(0.75, 1.33), principal point offsets
    U(±20) px, R̂_c rotation angle U(0, 60)° about the base's axis ([1, 1, 0] if it has none),
    p̂_c and x̂_p offsets U(±0.03) m per coordinate, and the point-noise seed when the base
    has noise. Alternatives the base gives explicitly (an Â, R̂_c, p̂_c or x̂_p matrix) are kept.
    """
    d: dict[str, Dist] = {}
    q0 = np.asarray(base.q0, float)
    if base.q_d is not None:
        qd = np.asarray(base.q_d, float)
        half = np.maximum(np.abs(q0 - qd), 0.01)
        centre = qd
    else:
        half, centre = np.full(6, 0.05), q0
    for j in range(6):
        lo, hi = round(float(centre[j] - half[j]), 6), round(float(centre[j] + half[j]), 6)
        d[f"start.q0.{j}"] = Dist("uniform", (lo, hi))
    est = dict(base.inputs.get("estimate") or {})
    if "A_bar" not in est:
        d["estimate.fku_scale"] = Dist("uniform", (0.75, 1.33))
        d["estimate.fkv_scale"] = Dist("uniform", (0.75, 1.33))
        d["estimate.u0_offset"] = Dist("uniform", (-20.0, 20.0))
        d["estimate.v0_offset"] = Dist("uniform", (-20.0, 20.0))
    if "R_c" not in est:
        if "R_c_axis" not in est:
            d["estimate.R_c_axis"] = Dist("const", ([1.0, 1.0, 0.0],))
        d["estimate.R_c_angle_deg"] = Dist("uniform", (0.0, 60.0))
    if "p_c" not in est:
        for j in range(3):
            d[f"estimate.p_c_offset.{j}"] = Dist("uniform", (-0.03, 0.03))
    if "x_p" not in est:
        for j in range(3):
            d[f"estimate.x_p_offset.{j}"] = Dist("uniform", (-0.03, 0.03))
        if float(est.get("x_p_noise", 0.0) or 0.0) > 0:
            d["estimate.seed"] = Dist("randint", (0, 999_999))
    return d


# ---------------------------------------------------------------- the campaign
@dataclass
class Campaign:
    """A validated campaign: base input form (T applied), distributions and the run table."""
    scenario: str
    base: dict[str, Any]
    seed: int
    runs: int
    backend: str
    T: float | None
    dists: dict[str, Dist]
    default_campaign: bool
    configuration: str = ""
    rows: list[dict[str, Any]] = field(default_factory=list, repr=False)

    def spec(self) -> dict[str, Any]:
        """The JSON spec written to ``campaign.json``."""
        return {"version": SPEC_VERSION, "scenario": self.scenario, "seed": self.seed,
                "runs": self.runs, "backend": self.backend, "T": self.T,
                "default_campaign": self.default_campaign,
                "distributions": {k: d.text() for k, d in self.dists.items()},
                "configuration": self.configuration, "base": self.base}

    def identity(self) -> str:
        """Everything that defines the rows except their number (``runs`` may grow)."""
        s = self.spec()
        s.pop("runs")
        return json.dumps(s, sort_keys=True)

    def task(self, index: int) -> dict[str, Any]:
        """The self-contained task of run ``index`` (what ``run_one`` takes)."""
        r = self.rows[index]
        return {"index": r["index"], "seed": r["seed"], "values": r["values"],
                "scenario": self.base, "backend": self.backend}


def _run_error(i: int, seed: int, e: ScenarioError, varied: list[str]) -> SweepError:
    hit = [f for f in varied if f == e.field or f.startswith(e.field + ".")
           or e.field.startswith(f + ".")]
    name = hit[0] if len(hit) == 1 else e.field
    return SweepError(name, f"run {i} (seed {seed}) makes an invalid scenario: {e}; "
                            "no run was started")


def build_campaign(scenario: str, runs: int, seed: int, vary: Mapping[str, Any] | None = None,
                   backend: str = "c", T: float | None = None) -> Campaign:
    """Load the base, parse the distributions, sample every row and validate each one.

    Raises ScenarioError (base scenario) or SweepError naming the field and the first run
    whose values make an invalid scenario, before anything runs.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SweepError("runs", f"must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError("seed", f"must be an integer >= 0, got {seed!r}")
    if backend not in ("c", "casadi", "numpy"):
        raise SweepError("backend", f"must be 'c', 'casadi' or 'numpy', got {backend!r}")
    base_s = sc.load(scenario)
    if T is not None:
        if not _finite(T) or not T > 0:
            raise SweepError("T", f"must be a positive number of seconds, got {T!r}")
        base_s = sc.with_overrides(base_s, {"integrator.T": float(T)})
    dists = {str(k): parse_dist(str(k), v) for k, v in (vary or {}).items()}
    default = not dists
    if default:
        dists = default_distributions(base_s)
    c = Campaign(scenario=str(scenario), base=base_s.inputs, seed=seed, runs=runs,
                 backend=backend, T=None if T is None else float(T), dists=dists,
                 default_campaign=default, configuration=base_s.configuration)
    varied = list(dists)
    for i in range(runs):
        s = row_seed(seed, i)
        values = sample_values(dists, s)
        try:
            sc.with_overrides(base_s, values)
        except ScenarioError as e:
            raise _run_error(i, s, e, varied) from None
        c.rows.append({"index": i, "seed": s, "values": values})
    return c


def load_sweep_file(path: str | Path) -> dict[str, Any]:
    """Read a sweep TOML file into a dict of FILE_KEYS (unknown keys refused)."""
    p = Path(path)
    if not p.is_file():
        raise SweepError("--file", f"no such sweep file {str(p)!r}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SweepError("--file", f"{str(p)!r} is not valid TOML: {e}") from None
    for k in data:
        if k not in FILE_KEYS:
            raise SweepError(k, f"unknown key in sweep file {str(p)!r}; allowed: "
                                f"{', '.join(FILE_KEYS)}")
    vary = data.get("vary", {})
    if not isinstance(vary, Mapping):
        raise SweepError("vary", f"must be a table of \"field\" = \"dist(...)\", got {vary!r}")
    flat: dict[str, Any] = {}

    def walk(prefix: str, node: Mapping[str, Any]) -> None:  # dotted keys may nest in TOML
        for k, v in node.items():
            name = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping) and "dist" not in v:
                walk(name, v)
            else:
                flat[name] = v
    walk("", vary)
    data["vary"] = flat
    return data
