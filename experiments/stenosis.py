"""Flow through a constriction, validated, and the thrombus at 0 / 30 / 50 % stenosis.

    python experiments/stenosis.py flow                 # ~3 min of one core
    python experiments/stenosis.py eccentric            # ~2 min
    python experiments/stenosis.py thrombus [--seeds 5 --t-end 0.1 --cases 0 0.3 0.5 0.5e1]
    python experiments/stenosis.py report [--cases ...]

``flow``: the periodic constricted channel (``scenes.constriction``, body force, Stokes
regime) at t = W^2 / nu (steady to 1e-4):

- against lubrication theory (``lumen.lubrication_flux``, ``lumen.periodic_pressure``):
  severity 0.3 over 4, 8 and 16 widths at 20 across, the flow rate and the pressure's
  swing along the period (binned over tenths of it), and the straight channel at 20 across
  (the discretisation's own error);
- self-convergence of a severe one, severity 0.5 over 4 widths, at 10 / 20 / 40 across:
  the flow rate, the observed order and the Richardson extrapolate;
- the vessel (dx = 2 um, Re 0.02, plasma), straight and 50 % stenosed: the flux through
  sections 10 dx wide upstream, at the throat and downstream, every ms over 10-40 ms.

``eccentric``: the same checks with the constriction on the lower wall alone (eccentricity
1): severity 0.3 over 4, 8 and 16 widths against lubrication theory, and the 50 % vessel's
flux.

``thrombus``: the vessel at dx = 2 um, Re 0.02, the model's rules, the injury on the
throat, for each case of ``--cases`` (``CASES``: severity 0 / 0.3 / 0.5 narrowing both
walls, and 0.5 on the injured wall alone), ``--seeds`` members each, every member one task
of the case's study (``sphjax.analysis.ensemble.run``, ``--out``/s<case>/re0.02_seed<K>/; a member
per core, or ``--workers N``; the same command continues an interrupted study). ``report``: per case the thrombus count, thickness and robust height at
the last output and over its second half, with 95 % intervals, each case against the
straight vessel (``ensemble.difference``; its runs must be among the cases), and the first
separation times; the cases not given keep their saved rows. Writes results/stenosis.json
(each verb its part) and the figure of the cases given (``--figure``, default
results/stenosis.png).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from common import ROOT, keep, panels

RESULT = ROOT / "results" / "stenosis.json"
OUT = ROOT / "runs" / "stenosis"
# label: (severity, eccentricity); "0.5e1" is the 50 % stenosis on the lower wall alone
CASES = {"0": (0.0, 0.0), "0.3": (0.3, 0.0), "0.5": (0.5, 0.0), "0.5e1": (0.5, 1.0)}
RE = 0.02
MEASURES = ("thrombus", "thickness", "robust_height")


def _steady_channel(
    resolution: int, severity: float, aspect: float, eccentricity: float = 0.0
) -> dict:
    """The constricted channel at t = W^2 / nu: flow rate and pressure against lubrication."""
    from sphjax import scenes
    from sphjax.physics import fluid, lumen
    from sphjax.running.simulation import build
    from sphjax.state import FLUID

    scene = scenes.constriction(
        resolution=resolution, severity=severity, aspect=aspect, eccentricity=eccentricity
    )
    sim = build(scene)
    g, nu = scene.geometry, scene.fluid.nu
    width = g.width
    steps = round(width**2 / nu / scene.dt)
    start = time.perf_counter()
    s = sim.advance(sim.init(), sim.params(), steps).state
    wall_s = time.perf_counter() - start
    is_fluid = np.asarray(s.kind) == FLUID
    rho = np.asarray(s.rho)[is_fluid]
    volume = scene.particle_mass / rho
    flux = float(np.sum(np.asarray(s.v)[is_fluid, 0] * volume) / g.length)
    walls = sim.layout.lumen
    theory = lumen.lubrication_flux(walls, 1e-4, nu, 0.0, g.length)
    eos = fluid.equation_of_state(scene.fluid.rho0, scene.c0, scene.fluid.gamma)
    p = np.asarray(eos.pressure(s.rho))[is_fluid]
    bins = np.linspace(0.0, g.length, 11)
    which = np.digitize(np.asarray(s.x)[is_fluid, 0], bins) - 1
    measured = np.array([p[which == k].mean() for k in range(10)])
    centres = 0.5 * (bins[1:] + bins[:-1])
    expected = scene.fluid.rho0 * lumen.periodic_pressure(walls, 1e-4, nu, 0.0, g.length, centres)
    measured, expected = measured - measured.mean(), expected - expected.mean()
    swing = float(expected.max() - expected.min())
    return {
        "resolution": resolution,
        "severity": severity,
        "aspect": aspect,
        "eccentricity": eccentricity,
        "particles": sim.n_particles,
        "steps": steps,
        "c0": scene.c0,
        "flux": flux,
        "flux_lubrication": theory,
        "flux_rel_error": flux / theory - 1.0,
        "pressure_swing_pa": swing,
        "pressure_max_error_of_swing": float(np.max(np.abs(measured - expected)) / swing)
        if severity > 0
        else None,
        "density_range": [float(rho.min() / 1000.0), float(rho.max() / 1000.0)],
        "wall_s": wall_s,
    }


def _vessel_flux(severity: float, eccentricity: float = 0.0) -> dict:
    """The vessel's flux through sections 10 dx wide upstream, at the throat and downstream,
    sampled every ms over 10-40 ms, as a fraction of the inflow's (mean and spread)."""
    from sphjax import scenes
    from sphjax.running.simulation import build
    from sphjax.state import FLUID

    scene = scenes.vessel(
        re=RE,
        dx=2e-6,
        stenosis=severity,
        stenosis_eccentricity=eccentricity,
        platelet_density=None,
    )
    sim = build(scene)
    lay, dx = sim.layout, scene.numerics.dx
    inflow = RE * scene.fluid.nu
    sections = {"upstream": 20e-6, "throat": 55e-6, "downstream": 100e-6}
    carry, params = sim.init(), sim.params()
    chunk = round(1e-3 / scene.dt)
    carry = sim.advance(carry, params, 10 * chunk)
    samples = {k: [] for k in sections}
    for _ in range(30):
        carry = sim.advance(carry, params, chunk)
        s = carry.state
        x, v = np.asarray(s.x), np.asarray(s.v)
        volume = scene.particle_mass / np.asarray(s.rho)
        is_fluid = np.asarray(s.kind) == FLUID
        for name, at in sections.items():
            slab = is_fluid & (np.abs(x[:, 0] - lay.x_in - at) < 5 * dx)
            samples[name].append(float(np.sum(v[slab, 0] * volume[slab]) / (10 * dx) / inflow))
    return {
        "severity": severity,
        "eccentricity": eccentricity,
        "flux_over_inflow": {k: float(np.mean(v)) for k, v in samples.items()},
        "spread": {k: float(np.std(v)) for k, v in samples.items()},
    }


def cmd_eccentric(args) -> None:
    """The constriction on the lower wall alone (eccentricity 1): severity 0.3 over 4, 8
    and 16 widths against lubrication theory, and the 50 % vessel's flux."""
    lub = [_steady_channel(20, 0.3, a, 1.0) for a in (4.0, 8.0, 16.0)]
    part = {
        "lubrication": lub,
        "vessel": {"re": RE, "dx": 2e-6, "t_s": [0.01, 0.04], "s0.5": _vessel_flux(0.5, 1.0)},
    }
    keep(RESULT, {"eccentric": part})
    for r in lub:
        print(
            f"s {r['severity']} e 1 aspect {r['aspect']:g}: Q/Q_lub - 1 = "
            f"{r['flux_rel_error']:+.4f}, pressure {r['pressure_max_error_of_swing']:.4f}"
        )
    print(part["vessel"])


def cmd_flow(args) -> None:
    lub = [_steady_channel(20, 0.3, a) for a in (4.0, 8.0, 16.0)]
    straight = _steady_channel(20, 0.0, 8.0)
    conv = [_steady_channel(n, 0.5, 4.0) for n in (10, 20, 40)]
    q = [c["flux"] for c in conv]
    order = float(np.log2(abs(q[0] - q[1]) / abs(q[1] - q[2])))
    extrapolated = q[2] + (q[2] - q[1]) / (2**order - 1)
    part = {
        "lubrication": lub,
        "straight": straight,
        "self_convergence": {
            "runs": conv,
            "order": order,
            "richardson_flux": extrapolated,
            "rel_error_of_each": [qk / extrapolated - 1 for qk in q],
        },
        "vessel": {"re": RE, "dx": 2e-6, "t_s": [0.01, 0.04]}
        | {f"s{sv:g}": _vessel_flux(sv) for sv in (0.0, 0.5)},
    }
    keep(RESULT, {"flow": part})
    for r in lub + [straight] + conv:
        print(
            f"s {r['severity']} aspect {r['aspect']:g} n {r['resolution']}: Q/Q_lub - 1 = "
            f"{r['flux_rel_error']:+.4f}, pressure {r['pressure_max_error_of_swing']}"
        )
    print(f"order {order:.2f}, errors {part['self_convergence']['rel_error_of_each']}")
    print(part["vessel"])


def cmd_thrombus(args) -> None:
    """Per case a study of ``--seeds`` members at Re ``RE``, all on one cluster."""
    import functools

    from sphjax import scenes
    from sphjax.analysis import ensemble
    from sphjax.running import cluster

    with cluster.connect(args.workers) as client:
        for case in args.cases:
            severity, eccentricity = CASES[case]
            scene = functools.partial(
                scenes.vessel, dx=2e-6, stenosis=severity, stenosis_eccentricity=eccentricity
            )
            out = Path(args.out) / f"s{case}"
            done = ensemble.run(
                scene,
                re=[RE],
                seeds=args.seeds,
                t_end=args.t_end,
                root=out,
                every=args.every,
                client=client,
            )
            print(case, [m["state"] for m in done.members], flush=True)


def member_dirs(root: Path) -> list[Path]:
    """The members of a case: a study's ``re*_seed*/``, or the ``member_*/`` of a sweep
    (how the cases were run before)."""
    return sorted(root.glob("re*_seed*")) or sorted(root.glob("member_*"))


def cmd_report(args) -> None:
    from sphjax.analysis import ensemble

    if "0" not in args.cases:
        raise SystemExit("report compares each case with the straight vessel: add 0 to --cases")
    rows, series = {}, {}
    for case in args.cases:
        dirs = member_dirs(Path(args.out) / f"s{case}")
        stats = ensemble.summary(dirs, windows=((0.5 * args.t_end, args.t_end),))
        (group,) = stats["groups"]
        rows[case] = group
    base = rows["0"]
    saved = json.loads(RESULT.read_text()).get("thrombus", {}) if RESULT.exists() else {}
    table = dict(saved.get("severities", {})) if saved.get("t_end") == args.t_end else {}
    for case, g in rows.items():
        entry = {"members": len(g["members"]), "first_separation": g.get("first_separation")}
        for name in MEASURES:
            obs = g["observables"][name]
            last = [m[-1] for m in obs["members"]]
            window = g["windows"][0][name] if g["windows"] else None
            entry[name] = {"at_end": ensemble.interval(last), "second_half_mean": window}
            if case != "0":
                ref = [m[-1] for m in base["observables"][name]["members"]]
                entry[name]["minus_straight"] = ensemble.difference(ref, last)
            series.setdefault(name, {})[case] = (g["t"], obs["mean"], obs["lo"], obs["hi"])
        table[case] = entry | {"severity": CASES[case][0], "eccentricity": CASES[case][1]}
    keep(RESULT, {"thrombus": {"re": RE, "dx": 2e-6, "t_end": args.t_end, "severities": table}})
    _figure(series, Path(args.figure))
    for case in rows:
        print(case, {k: round(table[case][k]["at_end"]["mean"], 8) for k in MEASURES})


def _figure(series: dict, path: Path) -> None:
    with panels(path, 1, len(MEASURES), figsize=(12, 3.4)) as (fig, axes):
        scale = {"thrombus": 1.0, "thickness": 1e6, "robust_height": 1e6}
        label = {
            "thrombus": "platelets",
            "thickness": "thickness (µm)",
            "robust_height": "robust height (µm)",
        }
        for ax, name in zip(axes, MEASURES, strict=True):
            for case, (t, mean, lo, hi) in series[name].items():
                k = scale[name]
                severity, eccentricity = CASES[case]
                side = ", lower wall" if eccentricity == 1 else ""
                ax.plot(np.asarray(t) * 1e3, np.asarray(mean) * k, label=f"{severity:.0%}{side}")
                ax.fill_between(
                    np.asarray(t) * 1e3, np.asarray(lo) * k, np.asarray(hi) * k, alpha=0.2
                )
            ax.set_xlabel("t (ms)")
            ax.set_ylabel(label[name])
        axes[0].legend()
        fig.suptitle(f"Thrombus on the throat, Re {RE}, dx = 2 µm: ensemble mean and 95 % interval")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    sub.add_parser("flow").set_defaults(func=cmd_flow)
    sub.add_parser("eccentric").set_defaults(func=cmd_eccentric)
    for verb, func in (("thrombus", cmd_thrombus), ("report", cmd_report)):
        r = sub.add_parser(verb)
        r.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
        r.add_argument("--seeds", type=int, default=5)
        r.add_argument("--t-end", type=float, default=0.1)
        r.add_argument("--every", type=float, default=0.005)
        r.add_argument("--out", default=str(OUT))
        if verb == "report":
            r.add_argument("--figure", default=str(ROOT / "results" / "stenosis.png"))
        else:
            r.add_argument(
                "--workers", type=int, default=None, help="processes (default: a core each)"
            )
        r.set_defaults(func=func)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
