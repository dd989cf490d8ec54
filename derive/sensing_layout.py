"""The camera-rate loops' two layouts, defined once: the sensing configuration vector and the
loop's extra state ``aux``. From these tables come the sensing header's ``SENS_`` and ``AUX_``
defines (used by both camera-rate C files) and the manifest's ``sensing.layout``, from which
every Python loop and wrapper packs and reads by name. The extra state ends with ``hist``, a
ring of the last latency + 1 true pixel vectors (2N each): its size depends on the run, so it
is the one entry after the table (``AUX_HIST``, ``AUX_SIZE(latency)``)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from . import layout

Entry = layout.Entry

# latency in steps, quantization grid (px, 0 = none), the true lens's radial distortion k1, k2,
# the image size (px), 1 when a feature outside the image drops out (on_fov_exit = "continue")
SENS: tuple[Entry, ...] = (("latency", "1"), ("quant", "1"), ("k1", "1"), ("k2", "1"),
                           ("width", "1"), ("height", "1"), ("fov_continue", "1"))
# step index, next frame, saturation scale and projections of the held command, joint-limit
# hits so far, visible features, the held u, the joints at a limit (0/1), then p_meas, p_hat,
# z_hat and the visible flags of the last frame
AUX: tuple[Entry, ...] = (("k", "1"), ("frame", "1"), ("scale", "1"), ("n_proj", "1"),
                          ("hits", "1"), ("n_visible", "1"), ("u", "NJ"), ("at_limit", "NJ"),
                          ("p_meas", "NR"), ("p_hat", "NR"), ("z_hat", "N"), ("visible", "N"))


def resolve(sizes: Mapping[str, int]) -> dict[str, list[dict[str, int | str]]]:
    return {"sens": layout.resolve(SENS, sizes), "aux": layout.resolve(AUX, sizes)}


def c_defines(prefix: str, blocks: Mapping[str, list[dict[str, int | str]]]) -> str:
    """The header's SENS_ and AUX_ defines, AUX_HIST and the AUX_SIZE(latency) macro."""
    aux = layout.c_defines(f"{prefix}_AUX", blocks["aux"]).splitlines()[:-1]   # no fixed SIZE
    return "\n".join([layout.c_defines(f"{prefix}_SENS", blocks["sens"]), *aux,
                      f"#define {prefix}_AUX_HIST {layout.total(blocks['aux'])}",
                      f"#define {prefix}_AUX_SIZE(latency) ({prefix}_AUX_HIST + "
                      f"((latency) + 1) * {prefix}_NR)"])


def manifest_entry(blocks: dict[str, list[dict[str, int | str]]]) -> dict[str, Any]:
    """The manifest's ``sensing`` entry of a configuration."""
    return {"layout": blocks, "layout_hash": layout.layout_hash(blocks),
            "aux_hist": layout.total(blocks["aux"])}
