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
# The thrombus height at chosen times is a differentiable function of the parameters
# (with the hard cutoffs of the paper smoothed over a width `smoothing`), so parameters
# can be fitted by gradient descent through the whole simulation. The height fitted is
# the one a run reports: the robust height (90th percentile) of the thrombus.
#
# This is a twin experiment: targets are made with known parameters, then we ask what
# they can determine (`fit.sensitivity`: the Jacobian and Fisher information of the
# targets in log parameters) before fitting from 40 % off.
#
# Tiny settings so that it runs in minutes on a CPU: a 20 µm x 10 µm vessel at 1 µm
# spacing (about 500 particles, 30 % platelets), springs 10x softer than the paper's,
# 600 steps, one fitted parameter (`d_ad`). The file format of the targets is that of
# `sphjax fit --targets FILE.json`.

# %%
import matplotlib.pyplot as plt

from sphjax import fit
from sphjax.fit import Objective, Targets

SCENE = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "dx": 1e-6,
    "platelet_fraction": 0.3,
    "smoothing": 2.5e-7,
    "K_ad": 9e8,
    "K_ag": 4.5e8,
    "paper_rules": True,  # a random start: platelets lie on the injury from t = 0
    "persist": 0.0,  # the thrombus from a platelet's first link: the run is 0.2 ms
    "dt": 3e-7,  # within the limits of every scene the fit builds (d_ad up to twice its start)
}
RE = 0.01
STEPS = 600
times = [STEPS // 2 * SCENE["dt"], STEPS * SCENE["dt"]]
TRUE = {"d_ad": 3e-6}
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
objective = Objective(probe)
_, _, heights = objective.value_and_grad(TRUE)
heights = [float(h) for h in heights[0]]
print("target robust heights (µm):", [round(h * 1e6, 3) for h in heights])

# %% [markdown]
# ## What these targets can determine
#
# The Jacobian of the heights in log d_ad, divided by an error of dx / 10 per height,
# and the Cramér-Rao standard error of log d_ad it implies (about a relative error).

# %%
sim = objective.sims[0]
s = fit.sensitivity(sim, times, objective.params(0, TRUE), list(TRUE), extra=objective.extra[0])
error = fit.standard_errors(s.fisher)
print("d (height / (dx/10)) / d log d_ad:", s.jacobian.ravel().round(4).tolist())
print(f"standard error of log d_ad: {float(error[0]):.3g}")

# %% [markdown]
# ## Fit from 40 % off
#
# The loss in d is a staircase smoothed over `smoothing`: a platelet joining or leaving the
# thrombus is a step that no gradient sees, and between steps the heights move only as
# the members' positions do. Where the standard error above is large, expect the fit to
# stop away from the truth: the data do not determine d_ad.

# %%
targets = Targets.from_dict(
    {"scene": SCENE, "series": [{"re": RE, "times": times, "heights": heights}], "fit": START}
)
result = fit.fit(Objective(targets), iterations=8, lr=0.15, progress=True)
for name in TRUE:
    print(f"{name}: true {TRUE[name]:.4g}, start {START[name]:.4g}, fitted {result.best[name]:.4g}")
print(f"stopped: {result.stopped}; {result.wall_s:.1f} s")

# %%
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot([row["loss"] for row in result.history], "o-")
ax.set(xlabel="iteration", ylabel="loss (squared spacings)", title="twin fit")
fig.tight_layout()
