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
# # Quickstart: a thrombus in the paper's vessel
#
# Build the vessel of Al-Saad et al. (2020), run it, look at the particles and at the
# height of the thrombus that grows on the injured wall. The settings are those of
# `sphjax run vessel --quick`, so that the notebook runs in about a minute on a laptop CPU:
# a coarse spacing (2 µm instead of the paper's 1 µm), the paper's fastest flow (Re 0.03,
# where a thrombus forms soonest) and 20 ms of flow, by which a thrombus of a few tens of
# platelets stands on the injury. For the figures in docs/ use
# `sphjax run vessel --out runs/vessel` (the paper's resolution; see docs/reproducing.md).

# %%
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Image

import sphjax

T_END = 0.02  # s of simulated flow; 0.2 s for a well-grown thrombus
RUN = Path("runs/quickstart")

# %% [markdown]
# ## The scene
#
# A scene is a frozen description of everything simulated. `vessel` takes the Reynolds
# number on the mean inlet velocity and the vessel width, and any of the paper's values
# (spacing, time step, spring constants, cutoffs, platelet fraction). `dt=None` chooses the
# largest time step the stability limits allow.

# %%
scene = sphjax.scenes.vessel(re=0.03, dx=2e-6, dt=None)
print(f"dt = {scene.dt:.3g} s, sound speed {scene.c0:.3g} m/s, {round(T_END / scene.dt)} steps")
print(scene.params)

# %% [markdown]
# ## Run it
#
# `simulate` writes the run directory: a snapshot per output, `trajectory.h5` (and
# `trajectory.xdmf` for ParaView), `observables.json` and `scene.toml`, the scene and
# parameters it ran with. `overwrite=True` lets a re-run replace the files the last one
# wrote there (and only those); without it an earlier run is never replaced.

# %%
result = sphjax.simulate(scene, t_end=T_END, out=RUN, every=T_END / 8, overwrite=True)
print(f"{result.sim.n_particles} particles, {result.wall_s:.1f} s wall time")
result.observables[-1]

# %% [markdown]
# ## Snapshots
#
# Plasma light grey, platelets dark grey, activated platelets red, the injured wall dark
# red. Each snapshot file reads back as a `State`.

# %%
files = sphjax.running.io.snapshot_files(RUN)
shown = [files[0], files[len(files) // 2], files[-1]]
fig, axes = plt.subplots(len(shown), 1, figsize=(10, 3.2 * len(shown)))
for ax, path in zip(axes, shown, strict=True):
    sphjax.analysis.plot.snapshot(sphjax.running.io.read_state(path), result.sim.layout, ax=ax)
fig.tight_layout()

# %% [markdown]
# ## Thrombus height against time
#
# The height is that of the highest activated platelet linked to the injured wall by a
# chain of springs; `result.observables` has one row per output (also in
# `observables.json`). The first platelets adhere after about 10 ms; activated platelets
# carried past then aggregate onto them, and the thrombus goes on growing and shedding
# emboli over tenths of a second (the figures of docs/reproducing.md).

# %%
fig, ax = plt.subplots(figsize=(6, 3.5))
sphjax.analysis.plot.series(
    result.observables, "height", None, "thrombus height (µm)", scale=1e6, ax=ax
)
for row in result.observables:
    print(
        f"t = {row['t']:.4f} s  height {row['height'] * 1e6:5.2f} µm  "
        f"thrombus {row['thrombus']} platelets ({row['adhered']} adhered)"
    )
thrombus = result.observables[-1]["thrombus"]
# the quick run holds 44 at 20 ms; before the first aggregation (~17 ms) it holds at most 4
assert thrombus >= 10, f"no thrombus formed by {T_END} s ({thrombus} platelets)"

# %% [markdown]
# ## Everything needed to re-make a figure is in the run directory
#
# `scene.toml` holds the fully resolved scene; `sphjax run --config runs/quickstart/scene.toml`
# repeats the run, and `sphjax.running.config.load` gives the same scene back.

# %%
print((RUN / "scene.toml").read_text()[:600])
assert sphjax.running.config.load(RUN / "scene.toml") == scene

# %% [markdown]
# The trajectory as plain numpy arrays, and an animation of the run:

# %%
traj = sphjax.running.io.load(RUN)
print(traj["t"], sorted(traj["snapshots"][0]))
gif = sphjax.analysis.animate.animate(RUN, RUN / "animation.gif", dpi=60, progress=False)
Image(filename=str(gif))
