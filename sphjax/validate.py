"""Analytic validation cases: Poiseuille, Couette (Morris et al. 1997), Taylor-Green."""

from __future__ import annotations

import math
import time

import numpy as np

from sphjax import analytic, runner, scenes
from sphjax.simulation import build
from sphjax.state import FLUID

POISEUILLE_TIMES = (0.0225, 0.045, 0.1125, 1.0)  # the last is steady state (error < 1e-4)
CASES = ("poiseuille", "couette", "taylor-green")


def _profile(sim, s):
    """u(y) of the fluid particles; sliced in numpy, since a jax slice of a new shape would
    compile (~50 ms)."""
    fluid = np.asarray(s.kind) == FLUID
    y = np.asarray(s.x)[fluid, 1] - sim.layout.y_lo
    return y, np.asarray(s.v)[fluid, 0], float(s.t)


def _compare(scene, sim, state) -> dict:
    """u(y) at ``state`` and its relative L2 error against the series solution."""
    y, u, t = _profile(sim, state)
    g, nu = scene.geometry, scene.fluid.nu
    if scene.name == "poiseuille":
        exact = analytic.poiseuille(y, t, g.width, float(scene.params.body_force[0]), nu)
    else:
        exact = analytic.couette(y, t, g.width, float(scene.params.wall_velocity), nu)
    return {"t": t, "l2_rel": analytic.l2_rel(u, exact), "y": y, "u": u}


def validate(
    case: str,
    resolution: int | None = None,
    times=None,
    progress: bool = False,
    repeats: int = 1,
    **numerics,
) -> dict:
    """Run a case and compare with its analytic solution (``progress``: a bar on a terminal).

    Returns {"case", "resolution", "particles", "steps", "dt", "wall_s", "compile_s",
    "errors": [{"t", "l2_rel"}], "profiles": [...]} (Taylor-Green: decay-rate error instead);
    ``wall_s`` is the stepping alone (each ``advance`` to its result), not the comparison
    with the analytic solution between the compared times; with ``repeats`` > 1 the run is
    repeated from the same start (the same result) and ``wall_s`` is the fastest.
    """
    if case not in CASES:
        raise ValueError(f"unknown case {case!r}: choose one of {CASES}")
    resolution = resolution or (32 if case == "taylor-green" else 20)
    scene = scenes.SCENES[case](resolution, **numerics)
    sim = build(scene)
    t0 = time.perf_counter()
    carry = sim.init()
    params = sim.params()
    carry = sim.advance(carry, params, 1)
    carry.state.x.block_until_ready()
    compile_s = time.perf_counter() - t0
    dt = scene.dt
    if case == "taylor-green":
        rate_exact = analytic.taylor_green_decay_rate(scene.geometry.length, scene.fluid.nu)
        times = times or tuple(np.linspace(0.0, 2.0 / rate_exact, 11)[1:])
    else:
        times = times or POISEUILLE_TIMES
    wall_s = math.inf
    for rep in range(repeats):
        bar = runner.progress_bar(round(times[-1] / dt), 1, progress and rep == 0, case)
        c, done, elapsed, states = carry, 1, 0.0, []
        for t in times:
            n = max(round(t / dt) - done, 0)
            start = time.perf_counter()
            c = sim.advance(c, params, n)
            c.state.x.block_until_ready()
            elapsed += time.perf_counter() - start
            done += n
            bar.update(n)
            states.append(c.state)
        bar.close()
        wall_s = min(wall_s, elapsed)
    result = {
        "case": case,
        "resolution": resolution,
        "particles": sim.n_particles,
        "steps": done,
        "dt": dt,
        "kernel": scene.numerics.kernel,
        "h_ratio": scene.numerics.h_ratio,
        "integrator": scene.numerics.integrator,
        "dtype": scene.numerics.dtype,
        "wall_s": wall_s,
        "compile_s": compile_s,
    }
    if case == "taylor-green":
        ts = [float(s.t) for s in [carry.state, *states]]
        ke = [float(np.sum(np.asarray(s.v) ** 2)) for s in [carry.state, *states]]
        rate = -np.polyfit(ts, np.log(ke), 1)[0]
        result["decay_rate"] = float(rate)
        result["decay_rate_exact"] = float(rate_exact)
        result["errors"] = [{"t": ts[-1], "decay_rate_rel": float(rate / rate_exact - 1)}]
    else:
        out = [_compare(scene, sim, state) for state in states]
        result["errors"] = [{"t": e["t"], "l2_rel": e["l2_rel"]} for e in out]
        result["profiles"] = [
            {"t": e["t"], "y": e["y"].tolist(), "u": e["u"].tolist()} for e in out
        ]
        result["width"] = scene.geometry.width
        result["scale"] = (
            float(scene.params.body_force[0])
            if case == "poiseuille"
            else float(scene.params.wall_velocity)
        )
        result["nu"] = scene.fluid.nu
    return result


def plot_profiles(result: dict, path) -> None:
    """Simulated points against the analytic curves at each compared time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    if result["case"] == "taylor-green":
        ax.text(0.1, 0.5, f"decay rate error {result['errors'][0]['decay_rate_rel']:.2e}")
    else:
        yy = np.linspace(0, result["width"], 200)
        exact = analytic.poiseuille if result["case"] == "poiseuille" else analytic.couette
        for prof in result["profiles"]:
            line = ax.plot(
                exact(yy, prof["t"], result["width"], result["scale"], result["nu"]), yy * 1e3
            )
            ax.plot(
                prof["u"],
                np.asarray(prof["y"]) * 1e3,
                ".",
                ms=3,
                color=line[0].get_color(),
                label=f"t = {prof['t']:.4g} s",
            )
        ax.set_xlabel("u (m/s)")
        ax.set_ylabel("y (mm)")
        ax.legend(fontsize=7)
    ax.set_title(f"{result['case']}, {result['resolution']} particles across")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
