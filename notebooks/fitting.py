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
# # Fitting adhesion parameters to thrombus heights with gradients
#
# The reason the solver is written in JAX: the thrombus height at chosen times is a
# differentiable function of the parameters (with the hard cutoffs of the paper smoothed
# over a width `smoothing`), so parameters are fitted by gradient descent through the whole
# simulation. This is a twin experiment: target heights are made with known parameters,
# the fit starts 40 % off and recovers them.
#
# Tiny settings so that it runs in minutes on a CPU: a 20 µm x 10 µm vessel at 1 µm spacing
# (about 500 particles), springs 10x softer than the paper's, 600 steps, one fitted
# parameter (`d_ad`). The file format of the targets is that of `sphjax fit --targets FILE.json`.

# %%
import matplotlib.pyplot as plt

import sphjax
from sphjax.fit import Objective, Targets, fit

SCENE = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "dx": 1e-6,
    "smoothing": 2.5e-7,
    "K_ad": 9e8,
    "K_ag": 4.5e8,
    "paper_rules": True,  # a random start: platelets lie on the injury from t = 0
    "persist": 0.0,  # the thrombus from a platelet's first link: the run is 0.3 ms
}
RE = 0.01
STEPS = 600

scene = sphjax.scenes.vessel(re=RE, **SCENE)
times = [STEPS // 2 * scene.dt, STEPS * scene.dt]
TRUE = {"d_ad": SCENE.get("d_ad", 3e-6)}
START = {name: 0.6 * value for name, value in TRUE.items()}

# %% [markdown]
# ## Targets from the true parameters
#
# `Objective` evaluates the loss (squared height misfit, in squared spacings) and its
# gradient; at the true parameters the heights it returns are the targets.

# %%
probe = Targets.from_dict(
    {"scene": SCENE, "series": [{"re": RE, "times": times, "heights": [0.0, 0.0]}], "fit": TRUE}
)
_, _, heights = Objective(probe).value_and_grad(TRUE)
heights = [float(h) for h in heights[0]]
print("target heights (µm):", [round(h * 1e6, 3) for h in heights])

# %% [markdown]
# ## Fit from 40 % off

# %%
targets = Targets.from_dict(
    {"scene": SCENE, "series": [{"re": RE, "times": times, "heights": heights}], "fit": START}
)
result = fit(Objective(targets), iterations=8, lr=0.15, progress=True)
for name in TRUE:
    print(f"{name}: true {TRUE[name]:.4g}, start {START[name]:.4g}, fitted {result.best[name]:.4g}")
print(f"stopped: {result.stopped}; {result.wall_s:.1f} s")

# %%
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.semilogy([row["loss"] for row in result.history], "o-")
ax.set(xlabel="iteration", ylabel="loss (squared spacings)", title="twin fit")
fig.tight_layout()
