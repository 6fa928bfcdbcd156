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
# # Validation: Poiseuille and Couette flow against the analytic solutions
#
# The start-up of plane Poiseuille flow (driven by a body force) and of plane Couette flow
# (the upper plate set moving at t = 0) have series solutions (Morris, Fox & Zhu 1997).
# `sphjax.analysis.validate.validate` runs a case from rest and compares the velocity profile
# u(y) of every fluid particle with the exact one at the benchmark's times, t = 0.0225,
# 0.045, 0.1125 s and at steady state (1 s), as a relative L2 error. Re = 0.0125, plates
# 1 mm apart, nu = 1e-6 m^2/s, 20 particles across (the paper's resolution).

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import sphjax
from sphjax.analysis import analytic

RESOLUTION = 20
EXACT = {"poiseuille": analytic.poiseuille, "couette": analytic.couette}

# %%
results = {case: sphjax.analysis.validate.validate(case, RESOLUTION) for case in EXACT}
for case, result in results.items():
    errors = ", ".join(f"{e['t']:.4g} s: {100 * e['l2_rel']:.2f} %" for e in result["errors"])
    print(f"{case:10s} {result['particles']} particles, {result['steps']} steps; L2 {errors}")

# %% [markdown]
# ## Profiles
#
# Each particle's velocity (dots) against the series solution (lines) at each time.

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
for ax, (case, result) in zip(axes, results.items(), strict=True):
    yy = np.linspace(0, result["width"], 200)
    for prof in result["profiles"]:
        exact = EXACT[case](yy, prof["t"], result["width"], result["scale"], result["nu"])
        (line,) = ax.plot(exact * 1e6, yy * 1e3, lw=1)
        ax.plot(
            np.asarray(prof["u"]) * 1e6,
            np.asarray(prof["y"]) * 1e3,
            ".",
            ms=2,
            color=line.get_color(),
            label=f"t = {prof['t']:.3g} s",
        )
    ax.set(title=case, xlabel="u (µm/s)", ylabel="y (mm)")
    ax.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## Convergence
#
# The same Poiseuille comparison at half the resolution, and the committed results at
# 40 and 80 particles across (`sphjax validate poiseuille --resolution N --json
# results/validate_poiseuille_N.json`): the error at steady state falls with the spacing.

# %%
coarse = sphjax.analysis.validate.validate("poiseuille", RESOLUTION // 2)
rows = {RESOLUTION // 2: coarse, RESOLUTION: results["poiseuille"]}
committed = Path(sphjax.__file__).resolve().parents[1] / "results"
for n in (40, 80):
    path = committed / f"validate_poiseuille_{n}.json"
    if path.exists():
        rows[n] = json.loads(path.read_text())
steady = {n: r["errors"][-1]["l2_rel"] for n, r in sorted(rows.items())}
for n, err in steady.items():
    print(f"{n:3d} across: steady-state L2 error {100 * err:.3f} %")
fig, ax = plt.subplots(figsize=(4.5, 3.5))
ax.loglog(list(steady), list(steady.values()), "o-")
ax.set(xlabel="particles across", ylabel="relative L2 error (steady)", title="Poiseuille")
fig.tight_layout()
assert steady[RESOLUTION] < steady[RESOLUTION // 2]
