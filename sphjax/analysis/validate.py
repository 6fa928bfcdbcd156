"""Analytic validation cases: Poiseuille, Couette (Morris et al. 1997), Womersley,
Taylor-Green."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence

import numpy as np

from sphjax import scenes
from sphjax.analysis import analytic
from sphjax.numerics.integrate import Carry
from sphjax.running import owned, runner, work
from sphjax.running.simulation import Simulation, build
from sphjax.scene import Scene, SceneError, brief
from sphjax.scenes import channels
from sphjax.state import FLUID, Params, State

POISEUILLE_TIMES = (0.0225, 0.045, 0.1125, 1.0)  # the last is steady state (error < 1e-4)
CASES = ("poiseuille", "couette", "taylor-green", "womersley")
TRANSIENT = 1e-4  # the start-up transient left when the Womersley case samples, of the amplitude


def _record(sim, steps: int, wall_s: float, compile_s: float) -> dict:
    """What every validation result says of its run: size, steps, dt, discretisation, time."""
    n = sim.scene.numerics
    return {
        "particles": sim.n_particles,
        "steps": steps,
        "dt": sim.scene.dt,
        "kernel": n.kernel,
        "h_ratio": n.h_ratio,
        "integrator": n.integrator,
        "dtype": n.dtype,
        "wall_s": wall_s,
        "compile_s": compile_s,
    }


def _profile(sim, s):
    """u(y) of the fluid particles; sliced in numpy, since a jax slice of a new shape would
    compile (~50 ms)."""
    fluid = np.asarray(s.kind) == FLUID
    y = np.asarray(s.x)[fluid, 1] - sim.layout.y_lo
    return y, np.asarray(s.v)[fluid, 0], float(s.t)


def _scaled(scene: Scene) -> tuple[float, float]:
    """(nu / s, 1 / s) of a scene whose inertia is scaled by s (``Numerics.inertia``): its
    equations are the flow's with the viscosity nu / s and the body force F / s, so that
    the exact solution it is checked against is theirs (the same steady state, a transient
    s times slower)."""
    s = scene.numerics.inertia
    return scene.fluid.nu / s, 1.0 / s


def _compare(scene, sim, state) -> dict:
    """u(y) at ``state`` and its relative L2 error against the series solution."""
    y, u, t = _profile(sim, state)
    g, (nu, per) = scene.geometry, _scaled(scene)
    if scene.name == "poiseuille":
        force = float(scene.params.body_force[0]) * per
        exact = analytic.poiseuille(y, t, g.width, force, nu)
    else:
        exact = analytic.couette(y, t, g.width, float(scene.params.wall_velocity), nu)
    return {"t": t, "l2_rel": analytic.l2_rel(u, exact), "y": y, "u": u}


def validate(
    case: str,
    resolution: int | None = None,
    times=None,
    progress: bool = False,
    repeats: int = 1,
    limits: work.Limits | None = None,
    **numerics,
) -> dict:
    """Run a case and compare with its analytic solution (``progress``: a bar on a terminal).

    Returns {"case", "resolution", "particles", "steps", "dt", "wall_s", "compile_s",
    "errors": [{"t", "l2_rel"}], "profiles": [...]} (Taylor-Green: decay-rate error instead);
    ``wall_s`` is the stepping alone (each ``advance`` to its result), not the comparison
    with the analytic solution between the compared times; with ``repeats`` > 1 the run is
    repeated from the same start (the same result) and ``wall_s`` is the fastest.
    ``"womersley"`` samples its own times (``womersley``, which takes ``numerics`` as its
    scene options: alpha, amplitude, ...) and is run once. The run's size is checked
    against ``limits`` before it is built (``work.check``).
    """
    planned = plan(case, resolution, times, repeats, limits, **numerics)
    if case == "womersley":
        return womersley(resolution or 20, progress=progress, limits=limits, **numerics)
    scene, times, resolution = planned["scene"], planned["times"], planned["resolution"]
    if case == "taylor-green":
        rate_exact = analytic.taylor_green_decay_rate(scene.geometry.length, _scaled(scene)[0])
    sim = build(scene)
    carry, params, compile_s = _first_step(sim)
    states, done, wall_s = _timed(sim, carry, params, times, repeats, progress, case)
    result = {
        "case": case,
        "resolution": resolution,
        **_record(sim, done, wall_s, compile_s),
    }
    if case == "taylor-green":
        result.update(_decay(carry.state, states, rate_exact))
    else:
        result.update(_profiles(case, scene, sim, states))
    return result


def plan(
    case: str,
    resolution: int | None = None,
    times=None,
    repeats: int = 1,
    limits: work.Limits | None = None,
    **numerics,
) -> dict:
    """A case checked before anything is built: its scene, resolution, compared times
    (None for womersley, which samples its own after ``start`` periods) and the work's
    ``size`` (``work.check`` against ``limits``); a case, option or size that cannot run is
    refused (SceneError)."""
    if case not in CASES:
        raise SceneError(f"unknown case {brief(case)}: choose one of {', '.join(CASES)}")
    if case == "womersley":
        if times is not None or repeats != 1:
            raise SceneError(
                "the womersley case samples one period of its own: drop times, repeats"
            )
        scene = scenes.womersley(resolution or 20, **numerics)
        g, p = scene.geometry, scene.params
        force, amplitude = float(p.body_force[0]), float(p.pulse_amplitude)
        period = float(p.pulse_period)
        start = startup_periods(g.width, force, scene.fluid.nu, amplitude, period)
        size = work.check(scene, (start + 1) * period, limits=limits)
        return {
            "scene": scene,
            "resolution": resolution or 20,
            "times": None,
            "start": start,
            "size": size,
        }
    resolution = resolution or (32 if case == "taylor-green" else 20)
    scene = scenes.SCENES[case](resolution, **numerics)
    if case == "taylor-green":
        rate_exact = analytic.taylor_green_decay_rate(scene.geometry.length, _scaled(scene)[0])
        times = times or tuple(np.linspace(0.0, 2.0 / rate_exact, 11)[1:])
    else:  # the same stages of the flow, s times later under a scaled inertia s
        times = times or tuple(t * scene.numerics.inertia for t in POISEUILLE_TIMES)
    size = work.check(scene, max(times), limits=limits)
    return {"scene": scene, "resolution": resolution, "times": times, "size": size}


def _first_step(sim: Simulation) -> tuple[Carry, Params, float]:
    """A carry one step in, the scene's params, and the seconds that took (the compile)."""
    t0 = time.perf_counter()
    params = sim.params()
    carry = sim.advance(sim.init(), params, 1)
    carry.state.x.block_until_ready()
    return carry, params, time.perf_counter() - t0


def _timed(
    sim: Simulation,
    carry: Carry,
    params: Params,
    times: Sequence[float],
    repeats: int,
    progress: bool,
    name: str,
) -> tuple[list[State], int, float]:
    """The states at ``times`` from ``carry`` (at step 1), the steps taken and the fastest
    stepping time of ``repeats`` runs (a bar ``name`` over the first, with ``progress``)."""
    dt = sim.scene.dt
    wall_s = math.inf
    for rep in range(repeats):
        bar = runner.progress_bar(round(times[-1] / dt), 1, progress and rep == 0, name)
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
    return states, done, wall_s


def _decay(first: State, states: list[State], rate_exact: float) -> dict:
    """The kinetic energy's decay rate over ``first`` and ``states`` against the exact one."""
    ts = [float(s.t) for s in [first, *states]]
    ke = [float(np.sum(np.asarray(s.v) ** 2)) for s in [first, *states]]
    rate = -np.polyfit(ts, np.log(ke), 1)[0]
    return {
        "decay_rate": float(rate),
        "decay_rate_exact": float(rate_exact),
        "errors": [{"t": ts[-1], "decay_rate_rel": float(rate / rate_exact - 1)}],
    }


def _profiles(case: str, scene: Scene, sim: Simulation, states: list[State]) -> dict:
    """The channel's u(y) at each state, its errors, and the width, drive scale and nu."""
    out = [_compare(scene, sim, state) for state in states]
    nu, per = _scaled(scene)
    scale = (
        float(scene.params.body_force[0]) * per
        if case == "poiseuille"
        else float(scene.params.wall_velocity)
    )
    return {
        "errors": [{"t": e["t"], "l2_rel": e["l2_rel"]} for e in out],
        "profiles": [{"t": e["t"], "y": e["y"].tolist(), "u": e["u"].tolist()} for e in out],
        "width": scene.geometry.width,
        "scale": scale,
        "nu": nu,
    }


def startup_periods(width, force, nu, amplitude, period, tolerance=TRANSIENT) -> int:
    """The whole periods from rest after which the start-up transient is below ``tolerance``
    of the oscillation's amplitude.

    From rest, u = u_p + u_tr: u_p the periodic state (``analytic.womersley``), u_tr the
    solution of du/dt = nu d^2u/dy^2, u = 0 at the walls, from -u_p(y, 0). Its L2 norm
    over y decays at least as its slowest mode, exp(-pi^2 nu t / W^2), so n periods
    suffice where exp(-pi^2 nu n T / W^2) ||u_p(., 0)|| <= tolerance ||A||, A(y) the
    oscillation's amplitude (|u - u_steady| at its largest over a period). At W = 1 mm,
    nu = 1e-6 m^2/s, a = 1: 0.90 s (1 period) at alpha = 1, 1.04 s (6) at 3, 1.30 s (83) at 10.
    """
    y = np.linspace(0.0, width, 401)
    at = functools.partial(analytic.womersley, y, width=width, force=force, nu=nu)
    steady = at(0.0, amplitude=0.0, period=period)
    cosine, sine = (at(t, amplitude=amplitude, period=period) - steady for t in (0, period / 4))
    ratio = np.linalg.norm(steady + cosine) / np.linalg.norm(np.hypot(cosine, sine))
    t = width**2 / (math.pi**2 * nu) * math.log(ratio / tolerance)
    return max(1, math.ceil(t / period))


def womersley(
    resolution: int = 20,
    progress: bool = False,
    limits: work.Limits | None = None,
    **scene_kw,
) -> dict:
    """The Womersley channel (``scenes.womersley``, options ``scene_kw``) from rest against
    ``analytic.womersley``, over one period once the start-up transient is below
    ``TRANSIENT`` = 1e-4 of the oscillation's amplitude (``startup_periods``).

    u(y) of every fluid particle is sampled at ``scenes.channels.PHASES`` = 16 equally
    spaced phases of that period (the scene's dt puts them on steps; a dt given that does
    not is rounded to the nearest step, and each sample is compared at its own t).
    ``l2_rel`` = sqrt(sum over samples and particles (u - u_exact)^2 / sum u_exact^2);
    ``l2_rel_oscillation`` the same for the oscillating part alone, u less its mean over
    the 16 phases (u_exact's mean is the steady Poiseuille flow). Returns the keys of
    ``validate`` and the scene's alpha, amplitude, period, steps_per_period and
    startup_periods; ``errors`` and ``profiles`` per phase.
    """
    planned = plan("womersley", resolution, limits=limits, **scene_kw)
    scene, start = planned["scene"], planned["start"]
    g, nu, p = scene.geometry, scene.fluid.nu, scene.params
    force, amplitude = float(p.body_force[0]), float(p.pulse_amplitude)
    period = float(p.pulse_period)
    sim = build(scene)
    carry, params, compile_s = _first_step(sim)
    phases = channels.PHASES
    marks = [round((start + k / phases) * period / scene.dt) for k in range(phases)]
    bar = runner.progress_bar(marks[-1], 1, progress, "womersley")
    done, wall_s, out = 1, 0.0, []
    for mark in marks:
        begin = time.perf_counter()
        carry = sim.advance(carry, params, mark - done)
        carry.state.x.block_until_ready()
        wall_s += time.perf_counter() - begin
        bar.update(mark - done)
        done = mark
        y, u, t = _profile(sim, carry.state)
        out.append((t, y, u, analytic.womersley(y, t, g.width, force, nu, amplitude, period)))
    bar.close()
    u, exact = (np.stack([o[k] for o in out]) for k in (2, 3))
    return {
        "case": "womersley",
        "resolution": resolution,
        "alpha": g.width / 2 * math.sqrt(2 * math.pi / period / nu),
        "amplitude": amplitude,
        "period": period,
        **_record(sim, done, wall_s, compile_s),
        "steps_per_period": period / scene.dt,
        "startup_periods": start,
        "l2_rel": analytic.l2_rel(u, exact),
        "l2_rel_oscillation": analytic.l2_rel(u - u.mean(0), exact - exact.mean(0)),
        "errors": [{"t": t, "l2_rel": analytic.l2_rel(v, ex)} for t, _, v, ex in out],
        "profiles": [{"t": t, "y": y.tolist(), "u": v.tolist()} for t, y, v, _ in out],
        "width": g.width,
        "scale": force,
        "nu": nu,
    }


def exact_profile(result: dict):
    """``u(y, t)``: the analytic solution a ``validate`` result of a channel is compared with."""
    args = (result["width"], result["scale"], result["nu"])
    if result["case"] == "womersley":
        args += (result["amplitude"], result["period"])
    exact = {
        "poiseuille": analytic.poiseuille,
        "couette": analytic.couette,
        "womersley": analytic.womersley,
    }[result["case"]]
    return lambda y, t: exact(y, t, *args)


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
        exact = exact_profile(result)
        every = 4 if result["case"] == "womersley" else 1  # four of its sixteen phases
        for prof in result["profiles"][::every]:
            line = ax.plot(exact(yy, prof["t"]), yy * 1e3)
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
    owned.save_figure(fig, path, dpi=110)
    plt.close(fig)
