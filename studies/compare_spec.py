"""The plan of a paired comparison: cases × laws × draws, every input checked before any run.

A draw ``d`` of a case is the row of the sweep's campaign of that case with the same seed
(:func:`vsgen.studies.sweep_spec.row_seed`, :func:`~vsgen.studies.sweep_spec.sample_values`):
its start, calibration error and noise seeds are drawn once and given to EVERY law, which is
what makes the comparison paired. Random draws (the default) use the sweep's default
distributions (:func:`~vsgen.studies.sweep_spec.default_distributions`) plus, when the case has
camera noise, the camera's noise seed. ``nominal`` draws run the case as given; only the noise
seed varies between them (so a noiseless case allows one nominal draw).

Every case runs under one gains budget: ``controller.u_max`` (the joint-rate limit, rad/s) is set
to the same value for every law and case, and constant ``--set`` overrides apply to every case.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vsgen.runtime import laws as law_registry
from vsgen.runtime import scenario as sc
from vsgen.runtime.scenario import ScenarioError
from vsgen.studies.sweep_spec import Dist, SweepError, _finite, _literal, default_distributions, row_seed, sample_values

__all__ = ["CompareError", "Comparison", "CaseDraws", "build_comparison", "task_index",
           "parse_laws", "parse_sets", "ORACLE_LAWS", "DEFAULT_U_MAX", "COMPARE_VERSION",
           "NOISE_SEED_FIELD"]

COMPARE_VERSION = 1
DEFAULT_U_MAX = 1.0
NOISE_SEED_FIELD = "sensing.seed"
# laws that are given the true calibration: a reference, never a candidate for "the best law"
ORACLE_LAWS = ("ibvs_true",)


class CompareError(SweepError):
    """Invalid comparison; ``field`` names the offending option (``--laws``, ``CASES``, ...)."""

    kind = "compare"


def task_index(case: str, law: str, draw: int) -> int:
    """A stable 48-bit journal index of (case, law, draw): independent of which other cases,
    laws and draws the folder holds, so that a comparison may grow without renumbering."""
    h = hashlib.sha256(f"{case}\0{law}\0{int(draw)}".encode()).digest()
    return int.from_bytes(h[:6], "big")


@dataclass
class CaseDraws:
    """One case: its base (input form, overrides and budget applied), distributions and draws."""
    name: str
    base: dict[str, Any]
    configuration: str
    dists: dict[str, Dist]
    rows: list[dict[str, Any]] = field(default_factory=list, repr=False)

    def spec(self) -> dict[str, Any]:
        return {"base": self.base, "configuration": self.configuration,
                "distributions": {k: d.text() for k, d in self.dists.items()}}


@dataclass
class Comparison:
    """A validated comparison (see the module docstring)."""
    cases: dict[str, CaseDraws]
    laws: tuple[str, ...]
    runs: int
    seed: int
    backend: str
    u_max: float
    nominal: bool
    overrides: dict[str, Any]
    baseline: str

    def spec(self) -> dict[str, Any]:
        """The JSON spec written to ``campaign.json``."""
        return {"version": COMPARE_VERSION, "kind": "compare", "seed": self.seed,
                "runs": self.runs, "backend": self.backend, "u_max": self.u_max,
                "nominal": self.nominal, "overrides": self.overrides, "baseline": self.baseline,
                "laws": list(self.laws), "cases": {n: c.spec() for n, c in self.cases.items()}}

    def keys(self) -> list[tuple[str, str, int]]:
        """Every (case, law, draw), draw-major so that an interrupted run leaves whole pairs."""
        return [(c, law, d) for d in range(self.runs) for c in self.cases for law in self.laws]

    def task(self, case: str, law: str, draw: int) -> dict[str, Any]:
        """The self-contained task of one run (what :func:`compare_run.run_pair_member` takes)."""
        row = self.cases[case].rows[draw]
        return {"index": task_index(case, law, draw), "case": case, "law": law, "draw": draw,
                "seed": row["seed"], "values": row["values"], "scenario": self.cases[case].base,
                "backend": self.backend}


def parse_laws(text: str | None) -> tuple[str, ...]:
    """The laws of ``--laws a,b`` (default: every registered law), checked against the registry."""
    known = law_registry.names()
    if text is None:
        return known
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    if not names:
        raise CompareError("--laws", f"needs at least one law; allowed: {', '.join(known)}")
    bad = [n for n in names if n not in known]
    if bad:
        raise CompareError("--laws", f"unknown law {bad[0]!r}; allowed: {', '.join(known)}")
    return names


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` constants (``--set integrator.T=2``) as a dict of plain values."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise CompareError("--set", f"needs FIELD=VALUE, e.g. integrator.T=5, got {item!r}")
        out[name.strip()] = _literal(value)
    if "controller.u_max" in out or "controller.law" in out:
        raise CompareError("--set", "controller.u_max is the common budget (use --u-max) and "
                                    "controller.law is chosen by --laws")
    return out


def _distributions(base: sc.Scenario, nominal: bool) -> dict[str, Dist]:
    d = {} if nominal else default_distributions(base)
    if base.sensing.noisy:
        d[NOISE_SEED_FIELD] = Dist("randint", (0, 999_999))
    return d


def _case(name: str, overrides: Mapping[str, Any], u_max: float, nominal: bool, runs: int,
          seed: int) -> CaseDraws:
    try:
        base = sc.with_overrides(sc.load(name), {**overrides, "controller.u_max": u_max})
    except ScenarioError as e:
        raise CompareError(f"--set {e.field}", f"case {name}: {e}") from None
    dists = _distributions(base, nominal)
    if nominal and not dists and runs > 1:
        raise CompareError("--runs", f"case {name} has no camera noise: its nominal draws would "
                                     f"all be the same run; use --runs 1 with --nominal, or "
                                     "random draws (no --nominal)")
    case = CaseDraws(name, base.inputs, base.configuration, dists)
    for i in range(runs):
        s = row_seed(seed, i)
        values = sample_values(dists, s)
        try:
            sc.with_overrides(base, values)
        except ScenarioError as e:
            raise CompareError(e.field, f"case {name}, draw {i} (seed {s}) makes an invalid "
                                        f"scenario: {e}; no run was started") from None
        case.rows.append({"index": i, "seed": s, "values": values})
    return case


def build_comparison(cases: Sequence[str], laws: Sequence[str], runs: int, seed: int = 1,
                     backend: str = "c", u_max: float = DEFAULT_U_MAX, nominal: bool = False,
                     overrides: Mapping[str, Any] | None = None,
                     baseline: str | None = None) -> Comparison:
    """Check every option, load every case and draw (and validate) every row; nothing runs."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise CompareError("--runs", f"must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CompareError("--seed", f"must be an integer >= 0, got {seed!r}")
    if backend not in ("c", "casadi", "numpy"):
        raise CompareError("--backend", f"must be c, casadi or numpy, got {backend!r}")
    if not _finite(u_max) or not u_max > 0:
        raise CompareError("--u-max", f"must be a positive joint-rate limit in rad/s, got {u_max!r}")
    names = list(dict.fromkeys(c.strip().upper() for c in cases)) or ["S1"]
    for c in names:
        if c not in sc.BUILTIN:
            raise CompareError("CASES", f"unknown case {c!r}; allowed: {', '.join(sc.BUILTIN)}")
    laws = tuple(laws)
    if len(laws) < 2:
        raise CompareError("--laws", f"a comparison needs at least two laws, got {list(laws)}")
    base_law = baseline or ("adaptive" if "adaptive" in laws else laws[0])
    if base_law not in laws:
        raise CompareError("--baseline", f"must be one of the compared laws ({', '.join(laws)}), "
                                         f"got {base_law!r}")
    ov = dict(overrides or {})
    cd = {c: _case(c, ov, float(u_max), nominal, runs, seed) for c in names}
    cmp_ = Comparison(cd, laws, runs, seed, backend, float(u_max), nominal,
                      json.loads(json.dumps(ov)), base_law)
    idx = [task_index(*k) for k in cmp_.keys()]
    if len(set(idx)) != len(idx):  # 48-bit hashes: never seen, but a collision would lose runs
        raise CompareError("--runs", "two runs share a journal index; change --seed")
    return cmp_
