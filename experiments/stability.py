"""Where the solver breaks, against the explicit time-step limits (sphjax.scene.limits).

    python experiments/stability.py PART [PART ...]
    PART: dt, h, spring, spring_fine, disorder, sound, inertia, long, report   ("all": all)

Each part writes ``results/stability_PART.json``; ``report`` gathers them into
``results/stability.json`` and draws ``results/stability_*.png``. A run is *stable* when it
reaches its horizon without tripping the solver's guard (non-finite values, or a speed
above the sound speed) and without its density variation or largest speed growing past
twice those of the run at the theoretical limit (``boundary``). An explicit instability
grows geometrically, so once it starts it crosses these bounds within tens of steps; the
horizons (stated per part) are 10-50x that. Scenes are kept small (short vessel of
30 um, 10-20 particles across) so the sweeps fit a shared laptop-class CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from common import RESULTS, panels

import sphjax  # noqa: F401  (float64)
from sphjax import scenes
from sphjax.analysis import analytic, diagnostics
from sphjax.running.simulation import NonFiniteError, build
from sphjax.scene import SPRING_OMEGA_DT, Fluid, cell_reynolds, limits
from sphjax.state import FLUID, RESERVE, WALL

PAPER_DT = 5e-7


def save(part: str, data: dict) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"stability_{part}.json").write_text(json.dumps(data, indent=1))
    print(json.dumps(data, indent=1)[:3000])


def fluid_stats(state, scene) -> dict:
    """Density variation, kinetic energy and mass of the fluid particles."""
    fl, drho = diagnostics.density_error(scene, state)
    v = np.asarray(state.v, float)[fl]
    m = scene.particle_mass
    return {
        "t": float(state.t),
        "step": int(state.step),
        "drho_max": float(np.max(np.abs(drho))),
        "drho_mean": float(np.mean(drho)),
        "ke": float(0.5 * m * np.sum(v**2)),
        "mass": float(m * len(fl)),
        "n_active": int(np.count_nonzero(np.asarray(state.kind) != RESERVE) - n_wall(state)),
        "v_max": float(np.max(np.abs(v))) if len(v) else 0.0,
    }


def n_wall(state) -> int:
    return int(np.count_nonzero(np.asarray(state.kind) == WALL))


def channel_error(state, sim) -> float:
    """Relative L2 error of u(y) against the developed plane Poiseuille profile, mean U.

    Fluid particles in the middle third of the vessel (away from inlet and outlet)."""
    lay, g = sim.layout, sim.scene.geometry
    x = np.asarray(state.x, float)
    fl = np.asarray(state.kind) == FLUID
    mid = fl & (x[:, 0] > lay.x_in + g.length / 3) & (x[:, 0] < lay.x_in + 2 * g.length / 3)
    s = (x[mid, 1] - lay.y_lo) / g.width
    exact = 6.0 * float(sim.scene.params.inlet_velocity) * s * (1 - s)
    return analytic.l2_rel(np.asarray(state.v, float)[mid, 0], exact)


def poiseuille_error(state, scene, y_lo: float) -> float:
    """Relative L2 error of u(y) against the body-force driven plane Poiseuille flow started
    from rest (``analytic.poiseuille``) at the state's time, over the fluid particles."""
    fl = np.asarray(state.kind) == FLUID
    y = np.asarray(state.x[:, 1])[fl] - y_lo
    force = float(scene.params.body_force[0])
    exact = analytic.poiseuille(y, float(state.t), scene.geometry.width, force, scene.fluid.nu)
    return analytic.l2_rel(np.asarray(state.v[:, 0])[fl], exact)


def long_run(budget_s: float = 330.0, every: int = 500) -> None:
    """The vessel without platelets (dx = 2 um, h = 2 dx, dt = 2e-6 s), float64 and float32."""
    out = {}
    for dtype in ("float64", "float32"):
        scene = scenes.vessel(dx=2e-6, dt=None, platelet_density=None, dtype=dtype)
        sim = build(scene)
        params = sim.params()
        carry = sim.init(params)
        rows = [fluid_stats(carry.state, scene)]
        start = time.perf_counter()
        while time.perf_counter() - start < budget_s:
            carry = sim.advance(carry, params, every)
            carry = sim.refresh(carry)
            rows.append({**fluid_stats(carry.state, scene), "l2": channel_error(carry.state, sim)})
        out[dtype] = {
            "dt": scene.dt,
            "steps": rows[-1]["step"],
            "wall_s": time.perf_counter() - start,
            "particles": sim.n_particles,
            "rows": rows,
        }
        print(dtype, rows[-1], flush=True)
    save("long", out)


def with_numerics(scene, **changes):
    return scene.replace(numerics=dataclasses.replace(scene.numerics, **changes))


def probe(scene, steps: int, drho_lim: float, v_lim: float, chunk: int = 100) -> dict:
    """Run ``steps`` steps; stable unless the guard trips, the density variation exceeds
    ``drho_lim`` or a fluid speed exceeds ``v_lim`` (see ``boundary`` for the bounds)."""
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    worst = fluid_stats(carry.state, scene)
    worst = {k: worst[k] for k in ("drho_max", "v_max")}
    start = time.perf_counter()
    try:
        while int(carry.state.step) < steps:
            carry = sim.advance(carry, params, min(chunk, steps - int(carry.state.step)))
            stats = fluid_stats(carry.state, scene)
            worst = {k: max(worst[k], stats[k]) for k in worst}
            for key, lim in (("drho_max", drho_lim), ("v_max", v_lim)):
                if worst[key] > lim:
                    return {"stable": False, "failed_step": stats["step"], "reason": key, **worst}
    except NonFiniteError as err:
        return {"stable": False, "failed_step": err.step, "reason": str(err).split(" at step")[0]}
    return {"stable": True, **worst, "wall_s": time.perf_counter() - start}


def boundary(make, lo: float, hi: float, steps: int, grid, bisect: int = 4) -> dict:
    """Largest stable factor f of ``make(f)`` (a scene): the grid upwards, then bisection.

    The first grid point (the theoretical limit, f = 1) is the reference: a probe counts as
    unstable once its density variation exceeds 2x the reference's + 0.5 % or its largest
    fluid speed 2x the reference's (a stable run's flow does not depend on dt to this
    extent; a growing mode passes these bounds within tens of steps).
    """
    rows = []
    scale = make(grid[0]).scales.velocity
    bounds = {"drho_lim": 0.1, "v_lim": 10 * scale}

    def test(f):
        r = {"factor": f, **probe(make(f), steps, **bounds)}
        rows.append(r)
        print(f"  factor {f:.4g}: {r}", flush=True)
        return r["stable"]

    for k, f in enumerate(grid):
        ok = test(f)
        if k == 0 and ok:
            ref = rows[0]
            bounds = {"drho_lim": 2 * ref["drho_max"] + 0.005, "v_lim": 2 * ref["v_max"]}
        if ok:
            lo = max(lo, f)
        else:
            hi = min(hi, f)
            break
    for _ in range(bisect):
        mid = float(np.sqrt(lo * hi))
        if test(mid):
            lo = mid
        else:
            hi = mid
    return {"stable_max": lo, "unstable_min": hi, "steps": steps, "bounds": bounds, "probes": rows}


def short_vessel(**kw):
    """The vessel at the paper's resolution (dx = 1 um, h = 2 dx) but 30 um long."""
    kw = {"length": 30e-6, "injury_start": 5e-6, "injury_length": 20e-6, **kw}
    return scenes.vessel(**kw)


def dt_sweep() -> None:
    """Largest stable dt against each limit, for a scene where that limit binds."""
    out = {}
    # viscous: Poiseuille at 20 across (acoustic limit 10x above the viscous one)
    base = scenes.poiseuille(20)
    lim = limits(base)
    print("poiseuille viscous", lim, flush=True)
    out["poiseuille_viscous"] = {
        "limits": lim,
        "binding": "viscous",
        **boundary(
            lambda f: with_numerics(base, dt=f * lim["viscous"], force=True),
            1.0,
            16.0,
            2000,
            grid=[1, 2, 4],
        ),
    }
    # acoustic: the same channel with a sound speed 50x the criterion (acoustic binds 5x)
    fast = base.replace(fluid=Fluid(nu=base.fluid.nu, c0=50 * base.c0))
    lim = limits(fast)
    print("poiseuille acoustic", lim, flush=True)
    out["poiseuille_acoustic"] = {
        "limits": lim,
        "binding": "acoustic",
        "c0": fast.c0,
        **boundary(
            lambda f: with_numerics(fast, dt=f * lim["acoustic"], force=True),
            1.0,
            16.0,
            2000,
            grid=[1, 2, 4],
        ),
    }
    # the vessel (no platelets), dx = 1 um, h = 2 dx: is the paper's dt = 5e-7 s stable?
    ves = short_vessel(platelet_density=None)
    lim = limits(ves)
    print("vessel", lim, flush=True)
    out["vessel"] = {
        "limits": lim,
        "binding": min(lim, key=lim.get),
        "paper_dt_factor": PAPER_DT / min(lim.values()),
        **boundary(
            lambda f: with_numerics(ves, dt=f * min(lim.values()), force=True),
            1.0,
            8.0,
            1000,
            bisect=3,
            grid=[1, 1.5, 2, 3],
        ),
    }
    save("dt", out)


def h_sweep() -> None:
    """The vessel at the paper's dt = 5e-7 s: how small may h be?

    At fixed dt the viscous factor dt / (0.125 h^2 / nu) is (2 dx / h)^2 at dx = 1 um, so a
    sweep in that factor F is a sweep in h = 2 dx / sqrt(F), comparable with the dt sweep.
    """

    def make(f):
        return short_vessel(platelet_density=None, h_ratio=2.0 / np.sqrt(f), force=True)

    res = boundary(make, 1.0, 4.0, 1000, bisect=3, grid=[1.0, 1.5, 2.0, 3.0])
    res["h_min_stable_dx"] = 2.0 / np.sqrt(res["stable_max"])
    res["h_max_unstable_dx"] = 2.0 / np.sqrt(res["unstable_min"])
    save("h", res)


SPRINGS = [1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 3e12, 1e13, 3e13, 1e14]
SPRINGS_FINE = [2e10, 3e10, 5e10, 2e11, 3e11, 5e11]  # around the stability boundary


def spring_sweep(ks=tuple(SPRINGS), steps: int = 1000, chunk: int = 50) -> None:
    """K_ad from 1e7 to 1e14 1/s^2 (K_ag = K_ad / 2, the paper's ratio) at dt = 5e-7 s.

    K is a parameter, so one compiled step serves the whole sweep. The loop runs without
    the solver's guard (the jitted chunk directly) because a stable but stiff spring makes
    platelets oscillate faster than sound, which the guard would stop: the sweep records
    both. Numerically unstable = non-finite, or a platelet faster than 10 omega d_ad (a
    bounded oscillation of amplitude d_ad reaches omega d_ad).
    """
    scene = short_vessel()
    sim = build(scene)
    # the guard-free chunk (``Simulation.advance`` stops stepping an unhealthy state, which
    # would freeze a fast but bounded oscillation): this sweep classifies blow-ups itself
    run = jax.jit(
        lambda c, p, n: jax.lax.fori_loop(0, n, lambda _, c: sim.parts.step(c, p), c),
        static_argnums=2,
    )
    plate = np.asarray(sim.layout.platelet)
    d_ad = float(scene.params.d_ad)
    old = load("spring")
    rows = [r for r in old["rows"] if r["K_ad"] not in ks] if old else []
    for k in ks:
        params = sim.params(K_ad=k, K_ag=k / 2)
        carry = sim.init(params)
        omega = np.sqrt(k)
        bound = 10 * omega * d_ad
        speed_max, status = 0.0, "stable"
        while int(carry.state.step) < steps:
            carry = run(carry, params, chunk)
            v = np.asarray(carry.state.v)
            if not np.all(np.isfinite(v)):
                status = "non-finite"
                break
            speed_max = max(speed_max, float(np.max(np.linalg.norm(v[plate], axis=1))))
            if speed_max > bound:
                status = "growing"
                break
        row = {
            "K_ad": k,
            "omega_dt": float(omega * PAPER_DT),
            "status": status,
            "step": int(carry.state.step),
            "platelet_speed_max": speed_max,
            "mach_max": speed_max / scene.c0,
            "spring_limit_factor": float(PAPER_DT / (SPRING_OMEGA_DT / np.sqrt(k))),
        }
        rows.append(row)
        print(row, flush=True)
    rows.sort(key=lambda r: r["K_ad"])
    save("spring", {"dt": PAPER_DT, "steps": steps, "c0": scene.c0, "rows": rows})


def disorder(levels=(0.0, 0.05, 0.1, 0.2), seed: int = 0) -> None:
    """Poiseuille (20 across) started from randomly displaced positions (uniform, +-a dx)."""
    scene = scenes.poiseuille(20)
    sim = build(scene)
    params = sim.params()
    lay, dx = sim.layout, scene.numerics.dx
    times = np.concatenate([np.linspace(0.0125, 0.1, 8), np.linspace(0.15, 1.0, 18)])
    out = {"times": times.tolist(), "levels": {}}
    for a in levels:
        rng = np.random.default_rng(seed)
        s0 = sim.initial_state(params)
        x = np.asarray(s0.x).copy()
        fl = np.asarray(s0.kind) == FLUID
        x[fl] += a * dx * rng.uniform(-1, 1, (int(fl.sum()), 2))
        x[fl, 0] = np.mod(x[fl, 0], lay.extent[0])
        x[fl, 1] = np.clip(x[fl, 1], lay.y_lo + 0.25 * dx, lay.y_hi - 0.25 * dx)
        carry = sim.init(params, s0._replace(x=jnp.asarray(x)))
        errors = []
        for t in times:
            n = round(t / scene.dt) - int(carry.state.step)
            carry = sim.advance(carry, params, n)
            errors.append(poiseuille_error(carry.state, scene, lay.y_lo))
        out["levels"][str(a)] = {"l2": errors, **fluid_stats(carry.state, scene)}
        print(a, [round(e, 4) for e in errors], flush=True)
    save("disorder", out)


def sound_speed(factors=(0.25, 0.5, 1.0, 2.0, 4.0)) -> None:
    """Density variation and profile error against c0 = factor x the Morris criterion."""
    out = {"factors": list(factors)}
    # Poiseuille: body-force driven, no pressure gradient; Morris c from F L / delta
    base = scenes.poiseuille(20)
    rows = []
    for f in factors:
        scene = base.replace(fluid=Fluid(nu=base.fluid.nu, c0=f * base.c0))
        sim = build(scene)
        params = sim.params()
        carry = sim.advance(sim.init(params), params, round(1.0 / scene.dt))
        s = carry.state
        rows.append(
            {
                "factor": f,
                "c0": scene.c0,
                "dt": scene.dt,
                "l2": poiseuille_error(s, scene, sim.layout.y_lo),
                **fluid_stats(s, scene),
            }
        )
        print("poiseuille", rows[-1], flush=True)
    out["poiseuille"] = {"c_criterion": base.c0, "t": 1.0, "rows": rows}
    # the vessel (dx = 2 um, no platelets): the pressure drop sets the criterion
    base = scenes.vessel(dx=2e-6, dt=None, platelet_density=None)
    rows = []
    for f in factors[:-1]:
        scene = base.replace(fluid=dataclasses.replace(base.fluid, c0=f * base.c0))
        scene = with_numerics(scene, dt=None)
        sim = build(scene)
        params = sim.params()
        row = {"factor": f, "c0": scene.c0, "dt": scene.dt}
        try:
            carry = sim.advance(sim.init(params), params, round(2e-3 / scene.dt))
            row.update(l2=channel_error(carry.state, sim), **fluid_stats(carry.state, scene))
        except NonFiniteError as err:
            row.update(error=str(err))
        rows.append(row)
        print("vessel", row, flush=True)
    out["vessel"] = {"c_criterion": base.c0, "t": 2e-3, "rows": rows}
    save("sound", out)


def load(part: str) -> dict | None:
    path = RESULTS / f"stability_{part}.json"
    return json.loads(path.read_text()) if path.exists() else None


def summary(parts: dict) -> dict:
    """Measured boundaries against each limit: ratio = largest stable / theoretical limit."""
    out = {}
    if parts.get("dt"):
        for case, r in parts["dt"].items():
            limit = r["limits"][r["binding"]]
            out[f"{case}"] = {
                "limit": r["binding"],
                "theory_s": limit,
                "stable_max_s": r["stable_max"] * limit,
                "unstable_min_s": r["unstable_min"] * limit,
                "ratio": [r["stable_max"], r["unstable_min"]],
                "steps": r["steps"],
            }
        v = parts["dt"]["vessel"]
        out["vessel"]["paper_dt_stable"] = v["paper_dt_factor"] <= v["stable_max"]
    if parts.get("h"):
        h = parts["h"]
        out["vessel_h_at_paper_dt"] = {
            "limit": "viscous",
            "h_min_stable_dx": h["h_min_stable_dx"],
            "h_max_unstable_dx": h["h_max_unstable_dx"],
            "ratio": [h["stable_max"], h["unstable_min"]],
        }
    if parts.get("spring"):
        rows = parts["spring"]["rows"]
        ok = [r for r in rows if r["status"] == "stable"]
        bad = [r for r in rows if r["status"] != "stable"]
        mach = [r for r in ok if r["mach_max"] >= 1]
        out["spring"] = {
            "limit": f"spring {SPRING_OMEGA_DT}/sqrt(K) (omega dt = {SPRING_OMEGA_DT})",
            "K_stable_max": max(r["K_ad"] for r in ok) if ok else None,
            "K_unstable_min": min(r["K_ad"] for r in bad) if bad else None,
            "omega_dt_stable_max": max(r["omega_dt"] for r in ok) if ok else None,
            "omega_dt_unstable_min": min(r["omega_dt"] for r in bad) if bad else None,
            "ratio": [
                max(r["spring_limit_factor"] for r in ok) if ok else None,
                min(r["spring_limit_factor"] for r in bad) if bad else None,
            ],
            "K_guard_trips_min": min(r["K_ad"] for r in mach) if mach else None,
        }
    if parts.get("long"):
        out["long"] = long_summary(parts["long"])
    if parts.get("disorder"):
        d = parts["disorder"]
        base = d["levels"]["0.0"]["l2"]
        out["disorder"] = {
            a: {
                "l2_steady": r["l2"][-1],
                "l2_lattice_steady": base[-1],
                "t_within_2x_lattice": next(
                    (t for t, e, e0 in zip(d["times"], r["l2"], base, strict=True) if e <= 2 * e0),
                    None,
                ),
            }
            for a, r in d["levels"].items()
        }
    if parts.get("inertia"):
        keys = ("cell_reynolds", "stable_max", "unstable_min")
        out["inertia"] = {case: {k: r[k] for k in keys} for case, r in parts["inertia"].items()}
    return out


def long_summary(runs: dict) -> dict:
    """Drift over the long runs, and float32 against float64 at the steps both reached."""
    out = {}
    for dtype, r in runs.items():
        rows = r["rows"]
        e = [row["ke"] / row["mass"] for row in rows]  # kinetic energy per unit mass
        out[dtype] = {
            "steps": r["steps"],
            "t_s": rows[-1]["t"],
            "wall_s": r["wall_s"],
            "drho_max": [min(x["drho_max"] for x in rows), max(x["drho_max"] for x in rows)],
            "drho_mean_first_last": [rows[0]["drho_mean"], rows[-1]["drho_mean"]],
            "ke_per_mass_first_last": [e[0], e[-1]],
            "ke_per_mass_range": [min(e), max(e)],
            "l2_range": [min(x["l2"] for x in rows[1:]), max(x["l2"] for x in rows[1:])],
            "fluid_mass_range": [min(x["mass"] for x in rows), max(x["mass"] for x in rows)],
        }
    if {"float32", "float64"} <= set(runs):
        a = {row["step"]: row for row in runs["float64"]["rows"]}
        b = {row["step"]: row for row in runs["float32"]["rows"]}
        common = sorted(set(a) & set(b))
        last = common[-1]
        out["float32_vs_float64"] = {
            "step": last,
            "drho_mean_diff": abs(a[last]["drho_mean"] - b[last]["drho_mean"]),
            "ke_rel_diff_max": max(abs(b[s]["ke"] / a[s]["ke"] - 1) for s in common),
            "l2_diff_max": max(abs(b[s]["l2"] - a[s]["l2"]) for s in common if s),
        }
    return out


def _probe(ax, x, y, stable: bool) -> None:
    """One probe: a green o where it held, a red x where it did not."""
    ax.plot(x, y, "o" if stable else "x", color="tab:green" if stable else "tab:red")


def report() -> None:
    """Gather the parts into results/stability.json and draw the figures."""
    parts = {k: load(k) for k in PARTS if k not in ("report", "spring_fine")}
    data = {"summary": summary(parts), **{k: v for k, v in parts.items() if v}}
    (RESULTS / "stability.json").write_text(json.dumps(data, indent=1))
    print(json.dumps(data["summary"], indent=1))

    if parts.get("dt") or parts.get("h"):
        with panels(RESULTS / "stability_dt.png", figsize=(5.5, 4)) as (_, ax):
            for case, r in (parts.get("dt") or {}).items():
                for p in r["probes"]:
                    _probe(ax, p["factor"], case, p["stable"])
            for p in (parts.get("h") or {}).get("probes", []):
                _probe(ax, p["factor"], "vessel, dt=5e-7\nh = 2dx/sqrt(F)", p["stable"])
            ax.axvline(1.0, color="k", lw=0.8)
            ax.set_xscale("log")
            ax.set_xlabel("dt / theoretical limit (o stable, x unstable)")
            ax.set_title("stability boundary against the explicit limits")
    if parts.get("spring"):
        rows = parts["spring"]["rows"]
        with panels(RESULTS / "stability_spring.png", figsize=(5.5, 4)) as (_, ax):
            k = [r["K_ad"] for r in rows]
            ax.loglog(k, [max(r["mach_max"], 1e-6) for r in rows], "-", color="0.6")
            for r in rows:
                _probe(ax, r["K_ad"], max(r["mach_max"], 1e-6), r["status"] == "stable")
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
            ax.axvline(
                (SPRING_OMEGA_DT / PAPER_DT) ** 2, color="tab:blue", lw=0.8, label="spring limit"
            )
            ax.axvline((2 / PAPER_DT) ** 2, color="tab:purple", lw=0.8, label="omega dt = 2")
            ax.set_xlabel("K_ad (1/s^2), K_ag = K_ad / 2, dt = 5e-7 s")
            ax.set_ylabel("max platelet speed / c0")
            ax.legend(fontsize=7)
    if parts.get("long"):
        with panels(RESULTS / "stability_long.png", 1, 3, figsize=(12, 3.5)) as (_, axes):
            for dtype, r in parts["long"].items():
                t = [row["t"] for row in r["rows"]]
                axes[0].plot(t, [row["drho_max"] for row in r["rows"]], label=dtype)
                axes[1].plot(t, [row["ke"] for row in r["rows"]], label=dtype)
                axes[2].plot(t[1:], [row["l2"] for row in r["rows"][1:]], label=dtype)
            names = ["max |rho/rho0 - 1|", "kinetic energy (J/m)", "L2 vs Poiseuille"]
            for ax, name in zip(axes, names, strict=True):
                ax.set_xlabel("t (s)")
                ax.set_title(name)
                ax.legend(fontsize=7)
    if parts.get("disorder"):
        d = parts["disorder"]
        with panels(RESULTS / "stability_disorder.png", figsize=(5.5, 4)) as (_, ax):
            for a, r in d["levels"].items():
                ax.semilogy(d["times"], r["l2"], label=f"+-{float(a) * 100:.0f} % dx")
            ax.set_xlabel("t (s)")
            ax.set_ylabel("relative L2 error of u(y)")
            ax.set_title("Poiseuille from disordered positions")
            ax.legend(fontsize=7)
    if parts.get("sound"):
        snd = parts["sound"]
        with panels(RESULTS / "stability_sound.png", 1, 2, figsize=(9, 3.5)) as (_, axes):
            for case in ("poiseuille", "vessel"):
                rows = [r for r in snd.get(case, {}).get("rows", []) if "drho_max" in r]
                f = [r["factor"] for r in rows]
                axes[0].loglog(f, [r["drho_max"] for r in rows], "o-", label=case)
                axes[1].loglog(f, [r["l2"] for r in rows], "o-", label=case)
            axes[0].set_ylabel("max |rho/rho0 - 1|")
            axes[1].set_ylabel("relative L2 error of u(y)")
            for ax in axes:
                ax.set_xlabel("c0 / Morris criterion")
                ax.legend(fontsize=7)


INERTIA_CASES = (  # (scaled inertia s, delta-SPH's delta, platelets) of the vessel at dx = 2 um
    (1.0, 0.0, False),
    (4.0, 0.0, False),
    (10.0, 0.0, False),
    (10.0, 0.1, False),
    (1.0, 0.0, True),
    (10.0, 0.1, True),
)


def inertia_sweep(steps: int = 6000) -> None:
    """Largest stable dt of the vessel (dx = 2 um, Re 0.03) under a scaled inertia s, with
    and without density diffusion, as a factor of its limits (``scene.limits``: acoustic
    0.25 h sqrt(s) / c0 binds in every case), over ``steps`` steps (12 ms at s = 1)."""
    out = {}
    for s, dd, with_platelets in INERTIA_CASES:
        kw = {} if with_platelets else {"platelet_density": None}
        base = scenes.vessel(re=0.03, dx=2e-6, inertia=s, density_diffusion=dd, force=True, **kw)
        lim = limits(base)
        name = f"s{s:g}_dd{dd:g}" + ("_platelets" if with_platelets else "")
        print(name, lim, flush=True)
        out[name] = {
            "inertia": s,
            "density_diffusion": dd,
            "platelets": with_platelets,
            "cell_reynolds": cell_reynolds(base),
            "limits": lim,
            "binding": min(lim, key=lim.get),
            **boundary(
                lambda f, base=base, lim=lim: with_numerics(base, dt=f * min(lim.values())),
                0.25,
                4.0,
                steps,
                bisect=2,
                grid=[0.5, 1, 1.5, 2],
            ),
        }
    save("inertia", out)


PARTS = {
    "dt": dt_sweep,
    "h": h_sweep,
    "spring": spring_sweep,
    "spring_fine": lambda: spring_sweep(tuple(SPRINGS_FINE)),
    "disorder": disorder,
    "sound": sound_speed,
    "inertia": inertia_sweep,
    "long": long_run,
    "report": report,
}

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "parts",
        nargs="*",
        choices=[*PARTS, "all"],
        default=["all"],
        metavar="PART",
        help=f"one of {', '.join(PARTS)} or all (default), run in the order given",
    )
    names = ap.parse_args().parts
    for name in list(PARTS) if names == ["all"] else names:  # "report" comes last
        PARTS[name]()
