# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A Reynolds-number sweep in one compiled program
#
# `sphjax.running.sweep` runs a batch of simulations of one scene that differ only in their
# `Params` (here the inlet velocity, i.e. Re) under `jax.vmap` of the same step: one
# compilation, one program for the whole batch, sharded over the devices there are. The
# scene fixes what the batch shares (the particle layout, dt, the sound speed), so it is
# built for the most demanding member: `re_sweep` builds the vessel at the largest Re and
# stacks the inlet velocities of all of them. On a CPU, where the batch is slower than its
# members in turn, `sweep` runs them in turn unless asked (`batch=True`, as here, to show
# the batch: on a GPU it batches anyway).
#
# Small settings (2 µm spacing, 1 ms of flow) so that it runs in a minute or two on a CPU;
# the height-against-time figure of docs/reproducing.md for the three Re is the same sweep at the paper's
# settings (`sphjax sweep vessel --re 0.01 0.02 0.03 ...`).

# %%
import matplotlib.pyplot as plt
import numpy as np

import sphjax
from sphjax.running.sweep import member_params, re_sweep

RE = (0.01, 0.02, 0.03)
T_END = 0.001  # s

scene, params_batch = re_sweep(RE, dx=2e-6, dt=None)
print(f"dt = {scene.dt:.3g} s (set by Re = {max(RE)}), {round(T_END / scene.dt)} steps")
print("inlet velocities (m/s):", np.asarray(params_batch.inlet_velocity))

# %%
result = sphjax.sweep(
    scene, params_batch, T_END, every=T_END / 2, out="runs/sweep", overwrite=True, batch=True
)
print(f"{result.size} members, {result.path}, in {result.wall_s:.1f} s")

# %% [markdown]
# Every member has its own observables (and its own run directory under `runs/sweep/`,
# laid out as `sphjax run` writes one).

# %%
fig, ax = plt.subplots(figsize=(6, 3.5))
for re, rows in zip(RE, result.observables, strict=True):
    sphjax.analysis.plot.series(rows, "height", None, "thrombus height (µm)", 1e6, f"Re = {re}", ax)
fig.tight_layout()
for re, rows in zip(RE, result.observables, strict=True):
    print(f"Re = {re}: height {rows[-1]['height'] * 1e6:.2f} µm, adhered {rows[-1]['adhered']}")

# %% [markdown]
# ## A member is the same simulation run alone
#
# The batch changes nothing but the order of round-off: member 1 against `sphjax.simulate`
# with the same scene and that member's parameters.

# %%
alone = sphjax.simulate(
    scene,
    T_END,
    params=member_params(params_batch, 1),
    progress=False,
)
x_batch = np.asarray(result.state(1).x)
x_alone = np.asarray(alone.state.x)
scale = scene.numerics.dx
print(f"largest position difference: {np.max(np.abs(x_batch - x_alone)) / scale:.2e} dx")
assert np.max(np.abs(x_batch - x_alone)) < 1e-6 * scale
