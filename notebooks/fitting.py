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
# they can determine (`design.design`: the per-seed covariance of the targets measured
# over fresh seeds, the Jacobian of their mean, and the standard errors they imply)
# before fitting from 10 % off.
#
# Tiny settings so that it runs in minutes on a CPU: a 20 µm x 10 µm vessel at 1 µm
# spacing (about 500 particles, 30 % platelets), springs 10x softer than the paper's,
# 600 steps, one fitted parameter (`d_ad`). The file format of the targets is that of
# `sphjax fit --targets FILE.json`.

# %%
import matplotlib.pyplot as plt

from sphjax import fit
from sphjax.design import design
from sphjax.fit import Objective, Targets
from sphjax.simulator import Simulator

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
START = {name: 0.9 * value for name, value in TRUE.items()}
# d_ad within 2.35-3.1 um: above r0 + smoothing = 2.25 um, below which no bond holds
SPAN = 1.15

# %% [markdown]
# ## Targets from the true parameters
#
# `Objective` evaluates the loss (squared height misfit, in squared spacings) and its
# gradient; at the true parameters the heights it returns are the targets.

# %%
probe = Targets.from_dict(
    {
        "scene": SCENE,
        "series": [{"re": RE, "times": times, "heights": [0.0, 0.0]}],
        "fit": TRUE,
        "span": SPAN,
    }
)
objective = Objective(probe)
_, _, heights = objective.value_and_grad(TRUE)
heights = [float(h) for h in heights[0]]
print("target robust heights (µm):", [round(h * 1e6, 3) for h in heights])

# %% [markdown]
# ## What these targets can determine
#
# Each placement seed gives other heights. Over 8 fresh seeds: the per-seed spread of the
# heights, the slope of their mean in log d_ad (central differences at +-0.1 on the same
# seeds) and the Cramér-Rao standard error of log d_ad for a target that is one run (about
# a relative error). The target above is one run (the scene's own seed).

# %%
d = design(Simulator(probe), TRUE, range(100, 108))
print("per-seed spread of the heights (µm):", (d.covariance.diagonal() ** 0.5 * 1e6).round(2))
print("d mean height / d log d_ad (µm):", (d.jacobian.ravel() * 1e6).round(3).tolist())
print(f"standard error of log d_ad from one run: {float(d.standard_errors(1)[0]):.3g}")

# %% [markdown]
# ## Fit from 10 % off
#
# The loss in d is a staircase smoothed over `smoothing`: a platelet joining or leaving the
# thrombus is a step that no gradient sees, and between steps the heights move only as
# the members' positions do. Where the standard error above is large, expect the fit to
# stop away from the truth: the data do not determine d_ad.

# %%
targets = Targets.from_dict(
    {
        "scene": SCENE,
        "series": [{"re": RE, "times": times, "heights": heights}],
        "fit": START,
        "span": SPAN,
    }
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
