"""The one definition of two tables the generated code and its callers share.

1. The kernel's memory blocks (parameters, state, small state, info, work) as ordered
   (name, size expression) entries. `emit` turns them into the header's ``#define`` offsets,
   the kernel's private accessors and the manifest's ``kernel.layout``; the C backend packs
   and unpacks by name from that manifest entry. The sizes are expressions in the kernel's
   size symbols (P, N, NR, NJ, PP, NS, W3_NNZ, WB_NNZ, ZD_NNZ, CASADI_W; NJ the joints).
2. The symbol → input table: which entry of which function input each symbol of
   derive/symbols.py names. The CasADi builder, the numpy printer, the sampler and the tests
   all read it from here.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

Entry = tuple[str, str]

PARAMS: tuple[Entry, ...] = (
    ("A_bar", "6"), ("R_c", "9"), ("p_c", "3"), ("x_p", "3 * N"),
    ("pre", "16 * NJ"), ("post", "16 * NJ"), ("offset", "NJ"),   # the chain, column-major 4×4s
    ("p_d", "NR"), ("k", "1"), ("alpha", "1"), ("epsilon", "1"), ("u_max", "1"), ("adapt", "1"),
    ("Theta", "P"),
)
STATE: tuple[Entry, ...] = (("q", "NJ"), ("theta_hat", "P"), ("Gamma", "P * P"), ("s", "1"))
# the state without Gamma: the RK4 stage vectors and the rows of sim_run's small log
SMALL: tuple[Entry, ...] = (("q", "NJ"), ("theta_hat", "P"), ("s", "1"))
INFO: tuple[Entry, ...] = (
    ("u", "NJ"), ("p", "NR"), ("z", "N"), ("p_hat", "NR"), ("z_hat", "N"), ("scale", "1"),
    ("projections", "1"),
)
WORK: tuple[Entry, ...] = (
    ("g", "P"),                          # g = alpha Wbar' p_tilde + W3' e
    ("Y", "NR * PP"),                    # Y = Wbar Gamma, NR x PP row-major
    ("Ga", "P"),                         # Gamma a of the projection
    ("scales", "N"),                     # projection scales
    ("Ys", "4 * NR * PP"),               # the RK4 stages' Y
    ("A", "4 * NR * PP"),                # diag(c) Y of the final Gamma update
    ("Yp_g", "NR"),                      # low-rank scratch: Yp g,
    ("Yp_a", "NR"),                      # Yp a,
    ("Wbar_Yp", "NR * NR"),              # and Wbar Yp'
    ("W3_nz", "W3_NNZ"),                 # the nonzeros of W3, Wbar and Zd
    ("Wbar_nz", "WB_NNZ"),
    ("Zd_nz", "ZD_NNZ"),
    ("R_r", "9"), ("x_r", "3"), ("J_r", "6 * NJ"),   # the robot's pose and Jacobian at a stage
    ("p", "NR"), ("z", "N"), ("u", "NJ"),        # pixels, depths, control at a stage
    ("e", "NR"), ("p_tilde", "NR"),              # p - p_d and p - p_hat
    ("casadi", "CASADI_W"),              # CasADi's own work
    ("k1", "NS"), ("k2", "NS"), ("k3", "NS"), ("k4", "NS"),  # the RK4 stages
    ("xs", "NS"), ("x0", "NS"),          # a stage's point and the step's start
)
BLOCKS: dict[str, tuple[Entry, ...]] = {"params": PARAMS, "state": STATE, "small": SMALL,
                                        "info": INFO, "work": WORK}
# the C prefix of each block's private accessors in the kernel
C_PREFIX = {"params": "PAR", "state": "ST", "small": "SM", "info": "INFO", "work": "W"}


def size_of(expr: str, sizes: Mapping[str, int]) -> int:
    """The value of a size expression (integer arithmetic on the size symbols only)."""
    value = eval(expr, {"__builtins__": {}}, dict(sizes))  # expressions of this module
    return int(value)


def resolve(entries: Sequence[Entry], sizes: Mapping[str, int]) -> list[dict[str, int | str]]:
    """Offsets and sizes of one block: [{"name", "offset", "size"}, ...] in table order."""
    out: list[dict[str, int | str]] = []
    offset = 0
    for name, expr in entries:
        n = size_of(expr, sizes)
        out.append({"name": name, "offset": offset, "size": n})
        offset += n
    return out


def total(block: list[dict[str, int | str]]) -> int:
    return sum(int(e["size"]) for e in block)


def c_defines(prefix: str, block: list[dict[str, int | str]], comment: bool = False) -> str:
    """``#define <PREFIX>_<NAME> offset`` lines (names upper-cased) and the block's size."""
    lines = []
    for e in block:
        line = f"#define {prefix}_{str(e['name']).upper()} {e['offset']}"
        lines.append(line + (f"  /* {e['size']} */" if comment else ""))
    lines.append(f"#define {prefix}_SIZE {total(block)}")
    return "\n".join(lines)


# --- the symbol -> input table ----------------------------------------------------------------

def symbol_inputs(n_points: int, p: int) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Symbol name -> (input name, index in the input's natural numpy shape). ``nu`` is J_r u
    (formed inside the functions), ``Theta`` the estimate Θ̂ the functions take."""
    t: dict[str, tuple[str, tuple[int, ...]]] = {}
    for j in range(3):
        t[f"xr{j + 1}"] = ("x_r", (j,))
        t[f"pc{j + 1}"] = ("p_c", (j,))
        for k in range(3):
            t[f"Rr{j + 1}{k + 1}"] = ("R_r", (j, k))
            t[f"Rc{j + 1}{k + 1}"] = ("R_c", (j, k))
    for a in range(2):
        for j in range(3):
            t[f"a{a + 1}{j + 1}"] = ("A_bar", (a, j))
    for i in range(n_points):
        for k in range(3):
            t[f"x{k + 1}_{i + 1}"] = ("x_p", (k, i))
        for a, c in enumerate(("u", "v")):
            t[f"{c}_{i + 1}"] = ("p", (2 * i + a,))
            t[f"{c}d_{i + 1}"] = ("p_d", (2 * i + a,))
            t[f"{c}h_{i + 1}"] = ("p_hat", (2 * i + a,))
    for m in range(6):  # the twist ν = [v; ω]
        t[f"nu{m + 1}"] = ("nu", (m,))
    for j in range(p):
        t[f"thh{j}"] = ("Theta", (j,))
    return t


def symbol_values(names: Sequence[str], arrays: Mapping[str, np.ndarray],
                  table: Mapping[str, tuple[str, tuple[int, ...]]]) -> np.ndarray:
    """The values of the symbols ``names`` from input arrays (natural shapes) by the table;
    a symbol whose input is not in ``arrays`` is 0."""
    out = np.zeros(len(names))
    for i, name in enumerate(names):
        inp, idx = table[name]
        if inp in arrays:
            out[i] = np.asarray(arrays[inp], dtype=float)[idx]
    return out


# --- the kernel's integration methods and return codes ----------------------------------------

METHODS: tuple[tuple[str, int], ...] = (("rk4", 0), ("euler", 1))
# code -> (C suffix, what failed): a CasADi function by its short name, or a refused argument
ERRORS: tuple[tuple[int, str, str], ...] = (
    (1, "FKINE", "fkine"), (2, "JACOB0", "jacob0"), (3, "PIXELS", "pixels"), (4, "CORE", "core"),
    (5, "METHOD", "unknown integration method"), (6, "ARGUMENT", "invalid argument"),
)


def c_codes(prefix: str) -> str:
    """The header's method and error-code defines."""
    lines = [f"#define {prefix}_{name.upper()} {value}" for name, value in METHODS]
    lines.append(f"#define {prefix}_OK 0")
    lines += [f"#define {prefix}_ERR_{suffix} {code}  /* {what} */" for code, suffix, what in ERRORS]
    return "\n".join(lines)


def layout_hash(blocks: Mapping[str, list[dict[str, int | str]]]) -> str:
    """The fingerprint a kernel carries of its resolved layout: sha256 (16 hex digits) of the
    canonical JSON. The C backend recomputes it from the manifest and compares."""
    import hashlib
    import json
    text = json.dumps(blocks, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
