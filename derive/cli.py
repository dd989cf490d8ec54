"""Command-line front ends of the derivation side: ``vsgen derive`` and ``vsgen verify``."""
from __future__ import annotations

import argparse
import json
import sys

from .errors import DerivationError, VerificationError
from .geometry import CONFIGURATIONS


def verify_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="vsgen verify",
                                 description="Prove and check every identity of the paper for both configurations.")
    ap.add_argument("--json", action="store_true", help="print the results as a JSON list")
    ap.add_argument("--points", type=int, default=4, help="number of feature points (>= 4)")
    ap.add_argument("--joints", type=int, default=6,
                    help="joints of the arm of the finite-difference check (>= 1)")
    ap.add_argument("--configuration", choices=sorted(CONFIGURATIONS), action="append",
                    help="restrict to one configuration (repeatable)")
    ap.add_argument("--states", type=int, default=50, help="random states per numeric check (>= 50)")
    ap.add_argument("--engine", choices=["symengine", "sympy"], default="symengine",
                    help="engine for the symbolic proofs (SymPy is the slow reference)")
    args = ap.parse_args(argv)
    if args.states < 1:
        ap.error("--states must be >= 1")
    if args.joints < 1:
        ap.error("--joints must be >= 1")
    from . import verify
    try:
        results, seconds = verify.run(args.configuration, n_points=args.points,
                                      n_states=args.states, engine=args.engine,
                                      n_joints=args.joints)
    except DerivationError as exc:
        print(f"vsgen verify: derivation failed: {exc}", file=sys.stderr)
        return 2
    failed = [r for r in results if not r.passed]
    if args.json:
        print(json.dumps([r.to_json() for r in results], indent=2, ensure_ascii=False))
    else:
        print(verify.format_table(results))
        print(f"\n{len(results) - len(failed)} passed, {len(failed)} failed "
              f"({seconds:.1f} s, {args.points} points, {args.joints} joints)")
    try:
        verify.require_all(results)
    except VerificationError as exc:
        for line in str(exc).split("; "):
            print(f"vsgen verify: FAILED {line}", file=sys.stderr)
        return exc.exit_code
    return 0


def derive_main(argv: list[str]) -> int:
    from . import emit
    return emit.main(argv)
