# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # S1 walkthrough: the adaptive visual-servo law, camera in hand
#
# Run the built-in scenario S1 (a PUMA 560 with an uncalibrated camera in its hand, four
# feature points), look at the figures a visual-servo user expects, and turn the run into a
# data frame. Runs as a plain script (`python examples/s1_walkthrough.py [OUT_DIR]`) or as a
# notebook (jupytext).

# %%
import sys
from pathlib import Path

import vsgen

out = Path(sys.argv[1]) if len(sys.argv) > 1 and not sys.argv[1].startswith("-") \
    else Path("s1_walkthrough")
out.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## The scenario and the run
# `vsgen.load_scenario` validates everything up front; `overrides` changes dotted fields.

# %%
scenario = vsgen.load_scenario("S1")
print(scenario.name, scenario.configuration, f"{scenario.n_points} points",
      f"T = {scenario.integrator.T} s, dt = {scenario.integrator.dt} s")
result = vsgen.simulate(scenario, backend="c")
s = result.summary
print(f"status {s['status']}: RMS {s['rms_initial']:.1f} px -> {s['rms_final']:.3f} px, "
      f"1 px reached at t = {s['t_1px']} s")

# %% [markdown]
# ## Figures
# `vsgen.figures` returns matplotlib Figures (no backend is chosen for you): a notebook shows
# one when it is the last expression of a cell; here each is saved as a PNG.

# %%
figures = vsgen.figures(result)
for name, fig in figures.items():
    fig.savefig(out / f"{name}.png", dpi=90)
print("figures:", ", ".join(sorted(figures)))
figures["image_plane"]

# %% [markdown]
# ## A data frame
# One row per sample, indexed by t [s]; units in `df.attrs["units"]`.

# %%
df = result.to_dataframe()
print(df.shape)
print(df[["u1", "e_u3", "e_v3", "theta_hat[m12*x3_2]", "rms"]].iloc[::2000])
df[["rms", "pred_rms"]].iloc[::1000].to_csv(out / "rms.csv")
