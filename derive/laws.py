"""The laws beyond the paper's: the blocks of their generated closed loop and its options.

The laws reuse the derived model only through the CasADi functions of a configuration (Π̂ of
eq. (57) at Θ̂, the image Jacobian L(Θ̂), p̂ and ẑ of (36), W3 and W̄ of (21), (43), the depth
regressor): the generated ``laws`` C file adds the generic linear algebra (a Cholesky solve of
the damped normal equations, the Γ-weighted update and its projections) and the integrator.
One table here gives the header's offsets, the template's accessors and the manifest's
``laws.layout``; one tuple per option gives the codes (C defines, manifest, runtime).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from . import layout

Entry = layout.Entry

PARAMS: tuple[Entry, ...] = (
    ("A_bar", "6"), ("R_c", "9"), ("p_c", "3"), ("x_p", "3 * N"),
    ("pre", "16 * NJ"), ("post", "16 * NJ"), ("offset", "NJ"), ("p_d", "NR"),
    ("k", "1"), ("mu", "1"), ("alpha", "1"), ("epsilon", "1"), ("u_max", "1"),
    ("matrix", "1"), ("estimator", "1"), ("gauge", "1"),
    ("history_gain", "1"), ("history_s", "1"),
    ("excitation_amplitude", "1"), ("excitation_s", "1"),
    ("switch_px", "1"), ("k_transpose", "1"),
    ("theta_scale", "P"),              # S of the recorded-data estimate: |Θ̂(0)|, floored
)
# q and t first: a log row is the state up to Gamma (q, t, Θ̂)
STATE: tuple[Entry, ...] = (("q", "NJ"), ("t", "1"), ("theta_hat", "P"), ("Gamma", "P * P"),
                            ("H", "P * P"))
INFO: tuple[Entry, ...] = (
    ("u", "NJ"), ("p", "NR"), ("z", "N"), ("p_hat", "NR"), ("z_hat", "N"), ("scale", "1"),
    ("projections", "1"),
)
WORK: tuple[Entry, ...] = (
    ("R_r", "9"), ("x_r", "3"), ("J_r", "6 * NJ"), ("M", "NR * NJ"), ("A", "NJ * NJ"),
    ("e", "NR"), ("p_tilde", "NR"), ("W3", "NR * P"), ("Wbar", "NR * P"), ("W3M", "NR * P"),
    ("Wm", "NR * P"), ("Zd", "N * P"), ("g", "P"), ("Y", "NR * P"), ("Ga", "P"),
    ("HS", "P * P"), ("TW", "P"), ("TV", "P"),   # the recorded-data estimate's factor, iterates
    ("casadi", "CASADI_W"),
    ("k1", "NX"), ("k2", "NX"), ("k3", "NX"), ("k4", "NX"), ("xs", "NX"),
)
# the camera-rate loop's work (law_sensing.c): the ideal loop's WORK (its shared routines use
# those offsets), then these entries. Pose "now" at the frame's joint reading sits in R_r, x_r,
# J_r; the capture pose (the reading when the image was taken) here.
SAMPLED_WORK: tuple[Entry, ...] = WORK + (
    ("qm", "NJ"), ("qc", "NJ"), ("R_cap", "9"), ("x_cap", "3"), ("J_cap", "6 * NJ"),
    ("p_true", "NR"), ("z_true", "N"), ("p_meas", "NR"), ("p_use", "NR"),
    ("p_hat_cap", "NR"), ("z_hat_cap", "N"), ("th0", "P"), ("L_hat", "NR * NJ"),
    ("W_discard", "NR * P"), ("dx", "NX"),
    ("GY", "NR * P"), ("GX", "NR * P"), ("GM", "NR * NR"),          # the exact Gamma update
    ("EX", "(NR + 1) * (NR + 1)"), ("ET", "(NR + 1) * (NR + 1)"),   # the transpose flow's expm:
    ("EO", "(NR + 1) * (NR + 1)"), ("ES", "(NR + 1) * (NR + 1)"),   # X, term, sum, product
)
BLOCKS: dict[str, tuple[Entry, ...]] = {"params": PARAMS, "state": STATE, "info": INFO,
                                        "work": WORK}
C_PREFIX = {"params": "LP", "state": "LS", "info": "LI", "work": "LW"}
PUBLIC_TAG = {"params": "LAWS_PARAM", "state": "LAWS_STATE", "info": "LAWS_INFO"}

# the options' values in order: the code of a value is its index
MATRICES = ("Pi", "L")
ESTIMATORS = ("frozen", "paper", "prediction", "history")
GAUGES = ("none", "norm")
OPTIONS: dict[str, tuple[str, ...]] = {"matrix": MATRICES, "estimator": ESTIMATORS,
                                       "gauge": GAUGES}
C_OPTION_TAG = {"matrix": "MATRIX", "estimator": "EST", "gauge": "GAUGE"}
METHODS: tuple[tuple[str, int], ...] = (("rk4", 0), ("euler", 1))
INVERSE_ITERATIONS = 200   # of the recorded-data estimate (each: two triangular solves)
ERRORS: tuple[tuple[int, str, str], ...] = (
    (1, "FKINE", "fkine"), (2, "JACOB0", "jacob0"), (3, "PIXELS", "pixels"),
    (4, "MATRIX", "Pi or interaction"), (5, "PREDICT", "predict"),
    (6, "REGRESSORS", "regressors or depth_regressor"),
    (7, "SINGULAR", "damped normal equations not positive definite (mu = 0, M rank deficient)"),
    (8, "METHOD", "unknown integration method"), (9, "ARGUMENT", "invalid argument"),
    (10, "GAMMA_UPDATE", "the frame's Gamma update: I/(2h) + Wbar Gamma Wbar' not positive "
                         "definite (a non-finite or indefinite Gamma)"),
)
EXPM_TERMS = 18            # the Taylor terms of the transpose flow's matrix exponential


def resolve(sizes: Mapping[str, int]) -> dict[str, list[dict[str, int | str]]]:
    """Offsets and sizes of every block for the kernel's size symbols (plus NX, computed)."""
    state = layout.resolve(STATE, sizes)
    full = dict(sizes, NX=layout.total(state))
    return {name: layout.resolve(entries, full) for name, entries in BLOCKS.items()}


def resolve_sampled(sizes: Mapping[str, int]) -> list[dict[str, int | str]]:
    """Offsets and sizes of the camera-rate loop's work block."""
    full = dict(sizes, NX=layout.total(layout.resolve(STATE, sizes)))
    return layout.resolve(SAMPLED_WORK, full)


def c_layout(prefix: str, blocks: Mapping[str, list[dict[str, int | str]]]) -> tuple[str, str]:
    """The template's private accessors and the header's public offsets."""
    private = "\n".join(layout.c_defines(C_PREFIX[b], blocks[b], comment=True) for b in BLOCKS)
    public = "\n".join(layout.c_defines(f"{prefix}_{PUBLIC_TAG[b]}", blocks[b])
                       for b in PUBLIC_TAG)
    return private, public


def c_codes(prefix: str) -> str:
    """The header's option codes, methods and return codes."""
    lines = [f"#define {prefix}_{C_OPTION_TAG[opt]}_{value.upper()} {code}"
             for opt, values in OPTIONS.items() for code, value in enumerate(values)]
    lines += [f"#define {prefix}_LAWS_{name.upper()} {code}" for name, code in METHODS]
    lines.append(f"#define {prefix}_LAWS_INVERSE_ITERATIONS {INVERSE_ITERATIONS}")
    lines.append(f"#define {prefix}_LAWS_EXPM_TERMS {EXPM_TERMS}")
    lines += [f"#define {prefix}_LAWS_ERR_{suffix} {code}  /* {what} */"
              for code, suffix, what in ERRORS]
    return "\n".join(lines)


def manifest_entry(prefix: str, blocks: dict[str, list[dict[str, int | str]]],
                   work_size: int, iwork_size: int) -> dict[str, Any]:
    """The manifest's ``laws`` entry of a configuration."""
    return {"layout": blocks, "layout_hash": layout.layout_hash(blocks),
            "work_size": work_size, "iwork_size": iwork_size,
            "n_state": layout.total(blocks["state"]), "n_info": layout.total(blocks["info"]),
            "n_params": layout.total(blocks["params"]),
            "options": {k: list(v) for k, v in OPTIONS.items()}, "methods": dict(METHODS),
            "errors": {str(code): what for code, _, what in ERRORS},
            "inverse_iterations": INVERSE_ITERATIONS,
            "entry": f"{prefix}_laws_sim_run"}


def sampled_manifest_entry(prefix: str, work: list[dict[str, int | str]],
                           iwork_size: int) -> dict[str, Any]:
    """The manifest's ``law_sensing`` entry (the laws' camera-rate loop) of a configuration."""
    return {"work": work, "layout_hash": layout.layout_hash({"work": work}),
            "work_size": layout.total(work), "iwork_size": iwork_size,
            "expm_terms": EXPM_TERMS, "entry": f"{prefix}_law_sensing_run"}
