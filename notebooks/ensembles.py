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
# # The thrombus as a stochastic process: ensembles over seeds
#
# Whether a platelet is caught depends on where the platelets happen to be, so one run is
# one sample of the thrombus, and a claim about it (say, "thinner at higher flow") needs
# an ensemble and an interval. The platelet placement and the inflow's draws are keyed on
# a seed that is data, so `sphjax.sweep(..., seeds=...)` runs every member once per seed
# in one compiled program, and `sphjax.analysis.ensemble` turns run directories into means with
# 95 % bootstrap intervals.
#
# Small settings (2 µm spacing, 20 ms of flow, 4 seeds) so that it runs in a few minutes on
# a CPU; `experiments/ensembles.py` runs the paper's three Re with 8 seeds to 0.2 s.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import sphjax
from sphjax.running.sweep import re_sweep

RE = (0.02, 0.03)
SEEDS = range(4)
T_END = 0.02  # s: a thrombus forms from about 0.015 s at these Re

scene, params_batch = re_sweep(RE, dx=2e-6, dt=None)
result = sphjax.sweep(
    scene, params_batch, T_END, every=T_END / 5, out="runs/ensemble", seeds=SEEDS, overwrite=True
)
print(f"{result.size} members (Re x seed) in {result.wall_s:.1f} s; seeds {result.seeds}")

# %% [markdown]
# Every member wrote a run directory (`runs/ensemble/member_KKK/`, its `scene.toml` with
# its own seed, so `sphjax run --config` repeats it alone). `ensemble.summary` pools any
# such directories (these, or runs made elsewhere) and groups them by Re.

# %%
dirs = sorted(Path("runs/ensemble").glob("member_*"))
stats = sphjax.analysis.ensemble.summary(dirs)
for g in stats["groups"]:
    count = g["observables"]["thrombus"]
    print(
        f"Re {g['key']:g}: {len(g['members'])} members, thrombus at {g['t'][-1]:.3f} s: "
        f"{count['mean'][-1]:.1f} platelets, 95 % interval {count['lo'][-1]} - {count['hi'][-1]}"
    )

# %% [markdown]
# The mean and its band against time, per Re:

# %%
fig, ax = plt.subplots(figsize=(5, 3.5))
for g in stats["groups"]:
    t, obs = np.asarray(g["t"]), g["observables"]["thrombus"]
    lo = [np.nan if v is None else v for v in obs["lo"]]
    hi = [np.nan if v is None else v for v in obs["hi"]]
    (line,) = ax.plot(t, obs["mean"], label=f"Re {g['key']:g}")
    ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.25)
ax.set(xlabel="t (s)", ylabel="platelets in the thrombus")
ax.legend()
plt.show()

# %% [markdown]
# Does the ensemble resolve an order between the two flows? The difference of the means
# at the last output, with its 95 % interval: `sign` is -1 or +1 only where the interval
# excludes 0.

# %%
low, high = stats["groups"]
final = [[m[-1] for m in g["observables"]["thrombus"]["members"]] for g in (low, high)]
sphjax.analysis.ensemble.difference(*final)
