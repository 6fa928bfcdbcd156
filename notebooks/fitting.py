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
# # Fitting adhesion parameters: a gradient fit and a posterior
#
# The thrombus measures at chosen times are differentiable functions of the parameters
# (with the hard cutoffs of the paper smoothed over a width `smoothing`), so parameters
# can be fitted by gradient descent through the whole simulation. Here the measure fitted
# is the thrombus's platelet count (`"observable": "count"`), which d_ad sets by how many
# platelets come within reach of the injury.
#
# This is a twin experiment: targets are made with known parameters, then we ask what
# they can determine (`design.design`: the per-seed covariance of the targets measured
# over fresh seeds, the Jacobian of their mean, and the standard errors they imply), fit
# from 20 % off, and sample the posterior on a synthetic likelihood (`posterior.posterior`:
# fresh seeds at every evaluation).
#
# Tiny settings so that it runs in a few minutes on a laptop CPU: a 20 µm x 10 µm vessel at
# 1 µm spacing (about 500 particles, 30 % platelets), springs 10x softer than the paper's,
# 600 steps, one fitted parameter (`d_ad`), a posterior of a few walkers and steps (a
# demonstration of the calls, not a converged chain). The file format of the targets is
# that of `sphjax fit --targets FILE.json` (and of `sphjax fit --posterior`).

# %%
import math
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from sphjax.analysis import fit, posterior
from sphjax.analysis.design import design
from sphjax.analysis.fit import Objective, Targets
from sphjax.analysis.simulator import Simulator

SCENE = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "dx": 1e-6,
    "platelet_fraction": 0.3,
    # the taper of the cutoffs, 0.5 um: wider than the gaps between the lattice's distances
    # near d_ad (2.83, 3, 3.16, 3.61 um), so that the count moves with d_ad between them
    "smoothing": 5e-7,
    "K_ad": 9e8,
    "K_ag": 4.5e8,
    "paper_rules": True,  # a random start: platelets lie on the injury from t = 0
    "persist": 0.0,  # the thrombus from a platelet's first link: the run is 0.2 ms
    "dt": 3e-7,  # within the limits of every scene the fit builds
}
RE = 0.01
STEPS = 600
times = [STEPS // 2 * SCENE["dt"], STEPS * SCENE["dt"]]
TRUE = {"d_ad": 3e-6}
START = {name: 1.2 * value for name, value in TRUE.items()}
# d_ad within 2.77-4.68 um (the fit's box, and the posterior's prior): above r0 + smoothing = 2.5 um
SPAN = 1.3


def targets_with(counts, fitted, span, seeds=None):
    d = {
        "scene": SCENE,
        "series": [{"re": RE, "times": times, "heights": counts}],
        "fit": fitted,
        "span": span,
        "observable": "count",
    }
    return Targets.from_dict(d if seeds is None else {**d, "seeds": seeds})


# %% [markdown]
# ## Targets from the true parameters
#
# `Objective` evaluates the loss (squared misfit of the counts) and its gradient; at the
# true parameters the counts it returns are the targets. The targets are one run, the
# scene's own seed, the one the fit runs too: the fit below can reach a zero loss (a
# demonstration of the gradient's path; the posterior further down never sees the
# targets' seeds).

# %%
_, _, counts = Objective(targets_with([0.0, 0.0], TRUE, 1.15)).value_and_grad(TRUE)
counts = [float(c) for c in counts[0]]
print("target counts:", [round(c, 2) for c in counts])

# %% [markdown]
# ## What these targets can determine
#
# Each placement seed gives other counts. Over 6 fresh seeds: the per-seed spread of the
# counts, the slope of their mean in log d_ad (central differences at +-0.1 on the same
# seeds) and the Cramér-Rao standard error of log d_ad for a target that is one run (about
# a relative error). It comes out large: over seeds, the count of one run hardly moves
# with d_ad near 3 µm against its per-seed spread, so one run does not determine d_ad. The
# fit below runs the targets' own seed (common random numbers): it shows the gradient's
# path to the truth, not what the data determine; the posterior shows that.

# %%
targets = targets_with(counts, START, SPAN)
simulator = Simulator(targets)
d = design(simulator, TRUE, range(100, 106))
print("per-seed spread of the counts:", (d.covariance.diagonal() ** 0.5).round(2))
print("d mean count / d log d_ad:", d.jacobian.ravel().round(2).tolist())
print(f"standard error of log d_ad from one run: {float(d.standard_errors(1)[0]):.3g}")

# %% [markdown]
# ## Fit from 20 % off
#
# Adam in log d_ad, its gradient through the 600 steps. The count is a staircase smoothed
# over `smoothing`: the gradient sees the platelets whose distance to a wall or a member
# lies on the taper.

# %%
result = fit.fit(Objective(targets), iterations=6, lr=0.1, progress=True)
for name in TRUE:
    print(f"{name}: true {TRUE[name]:.4g}, start {START[name]:.4g}, fitted {result.best[name]:.4g}")
print(f"stopped: {result.stopped}; {result.wall_s:.1f} s")
# the fit moved towards the truth: its log-distance to it is smaller than the start's
assert abs(math.log(result.best["d_ad"] / TRUE["d_ad"])) < abs(
    math.log(START["d_ad"] / TRUE["d_ad"])
)

# %%
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot([row["loss"] for row in result.history], "o-")
ax.set(xlabel="iteration", ylabel="loss", title="twin fit")
fig.tight_layout()

# %% [markdown]
# ## The posterior
#
# A point fit says nothing of what else fits. The posterior does: targets that are the mean
# count of 4 seeds the sampler never runs, a log-uniform prior on the box above, and emcee
# on the synthetic likelihood (the mean and covariance of 3 fresh seeds at every
# evaluation). With 4 walkers and 5 steps (the last 2 kept: 12 samples) the 90 % interval
# below is a rough one; `sphjax fit --posterior` runs the same with more of both, and
# `experiments/posterior.py` checks the intervals' coverage over twin data sets.

# %%
target_seeds = range(200, 204)
observed = simulator(TRUE, target_seeds).mean(0)
with tempfile.TemporaryDirectory() as scratch:
    post = posterior.posterior(
        simulator,
        observed,
        target_seeds,
        Path(scratch) / "chain.h5",
        walkers=4,
        steps=5,
        seeds_per_evaluation=3,
        progress=False,
    )
    lo, mid, hi = post.intervals["d_ad"]
    print(f"d_ad: true {TRUE['d_ad']:.3g}, median {mid:.3g}, 90 % interval [{lo:.3g}, {hi:.3g}]")
    print(f"{post.runs} runs, acceptance {post.acceptance:.2f}")
    posterior.corner(post, Path(scratch) / "corner.png", TRUE)
    plt.figure(figsize=(3.5, 3.5))
    plt.imshow(plt.imread(Path(scratch) / "corner.png"))
    plt.axis("off")
