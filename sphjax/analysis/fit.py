"""Fitting K_ad, K_ag, d_ad (and d_ag, r0) to target thrombus heights: by gradient
descent through the run (``fit``) or by a derivative-free search (``search``).

The loss of one target series (a flow rate, values H_k at times t_k) is

    L(theta) = (1/K) sum_k ((h(t_k; theta) - H_k) / dx)^2,

h a differentiable measure of the thrombus (``observables.differentiable``: by default the
robust height, the one a run reports) of the smooth model (Params.smoothing > 0), dx the
particle spacing (so L is in squared spacings; a count is compared as a number). Several
series (flow rates) add their losses. The gradient is reverse mode through the whole run, with nested
checkpointing (``sphjax.numerics.gradients``); pair-list capacity is fixed by a dry forward run and
every gradient run is checked for overflow.

Positive parameters are optimised in log space relative to their starting values,
u = log(theta / theta_start): u = 0 at the start, a step du is a relative change, and
theta stays positive. Each u is kept in [-log(span), log(span)] (theta within a factor
``span`` of its start); the scene's pair lists and time step are built for the upper end.
"""

from __future__ import annotations

import json
import math
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sphjax import scenes
from sphjax.analysis import observables
from sphjax.numerics import gradients
from sphjax.numerics.integrate import Carry
from sphjax.running import owned, work
from sphjax.running.simulation import Simulation, build, fitted
from sphjax.running.work import Limits
from sphjax.scene import Scene, SceneError, brief
from sphjax.state import Params, State

FITTABLE = ("K_ad", "K_ag", "d_ad", "d_ag", "r0")


class PairOverflowError(RuntimeError):
    """A pair list overflowed during a gradient run: pairs were missing, the value is wrong."""


class Aux(NamedTuple):
    values: jnp.ndarray  # (K,) the model's observable at the target times
    overflow: jnp.ndarray  # () bool: a pair list overflowed (value invalid)
    starved: jnp.ndarray  # () bool: the inflow park ran dry
    final: State  # the state at the last target time (for hard observables)
    finite: jnp.ndarray  # () bool: params, values and the final state finite (else L = NaN)


def capacity(sim: Simulation, params: Params, n_steps: int, max_extra: int = 64) -> int:
    """The smallest extra pair-list capacity (per particle, a multiple of 4) with which a
    forward run of ``n_steps`` from the initial state at ``params`` overflows no list (the
    dry run; ``simulation.fitted``, each list grown by 4 at a time)."""
    run = jax.jit(gradients.plain(sim.parts.step, n_steps))
    state = sim.initial_state(params)
    pairs, platelet_pairs = sim.allocate(state)
    primed = sim.parts.prime(state, pairs, platelet_pairs, params)
    carry = Carry(primed, pairs, platelet_pairs, jnp.asarray(False))

    def check(new):
        plate = new.platelet_pairs is not None and bool(new.platelet_pairs.overflow)
        return True, [bool(new.pairs.overflow), plate], False, False

    def grow(extra: int) -> int:
        if extra + 4 > max_extra:
            raise PairOverflowError(
                f"pair lists still overflow with {max_extra} extra slots per particle"
            )
        return extra + 4

    *_, extra = fitted(lambda c: run(c, params), carry, check, sim.allocate, grow)
    return max(extra)


def make_loss(
    sim: Simulation,
    times: Sequence[float],
    targets: Sequence[float],
    observable: str = "robust_height",
    tau: float | None = None,
    levels: int | None = None,
    extra: int = 0,
    seeds: Sequence[int] | None = None,
    window: float | None = None,
) -> Callable[[Params], tuple[jnp.ndarray, Aux]]:
    """``loss(params) -> (L, Aux)`` for one target series, pure and differentiable: wrap
    in ``jax.value_and_grad(loss, has_aux=True)``. ``observable``: the measure of the
    thrombus fitted (``observables.SMOOTH``; the lengths in m, ``count`` a number), the
    reported one under the hard rules (``observables.differentiable``). ``extra``: pair
    capacity from ``capacity`` (the caller must check ``Aux.overflow``). L is NaN, and
    ``Aux.finite`` false, where the parameters or the run are not finite.

    With ``seeds``, the targets are ensemble means: L compares the mean over one run per
    seed (in one program, ``gradients.observed_run``) with them; ``Aux.values`` is that mean, its
    flags hold for any member, and ``Aux.final`` holds every member's state.

    With ``window`` (s, a whole number of dt), the gradient is truncated: the run is cut
    into segments of that length ending at the last target time, and no gradient crosses
    a cut (``gradients.rollout``). L is unchanged; its gradient drops the parameters'
    effect on the state at each cut, a bias bought for a smaller spread across seeds over
    long horizons (``docs/fitting.md``)."""
    if sim.scene.platelets is None:
        raise SceneError("fitting needs platelets: build the scene with a platelet fraction")
    if observable not in observables.SMOOTH:
        raise SceneError(f"cannot fit {observable!r}: choose one of {observables.SMOOTH}")
    scale = 1.0 if observable == "count" else sim.scene.numerics.dx
    target = jnp.asarray(targets, sim.dtype)
    if target.shape != (len(times),):
        raise SceneError(f"{len(times)} target times but {target.shape[0]} values: give one each")
    observe = observables.measure(sim, observable, tau)
    steps = None if window is None else gradients.target_steps([window], sim.scene.dt)[0]
    run = gradients.observed_run(sim, observe, times, levels, extra, seeds, steps)

    def loss(params: Params):
        out = run(params)
        values = out.values if seeds is None else jnp.mean(out.values, 0)
        finite, overflow = jnp.all(out.finite), jnp.any(out.overflow)
        starved = jnp.any(out.final.starved)
        value = jnp.where(finite, jnp.mean(((values - target) / scale) ** 2), jnp.nan)
        return value, Aux(values, overflow, starved, out.final.state, finite)

    return loss


@dataclass(frozen=True)
class Series:
    """Targets of the fitted observable at times (s) for one flow rate (Reynolds number):
    heights in m (``Targets.observable``; a number for ``count``)."""

    re: float
    times: tuple[float, ...]
    heights: tuple[float, ...]


def _number(value, what: str, positive: bool = False) -> float:
    """``value`` as a finite float (positive if asked), else SceneError naming ``what``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or (positive and value <= 0):
        kind = "a positive finite number" if positive else "a finite number"
        raise SceneError(f"{what} must be {kind}, got {value!r}")
    return float(value)


def _series(s, k: int) -> Series:
    """One target series of a target file: a positive Re, times > 0 and heights >= 0."""
    if not isinstance(s, dict) or set(s) != {"re", "times", "heights"}:
        raise SceneError(f'series {k} must have exactly "re", "times" and "heights", got {s!r}')
    re = _number(s["re"], f"series {k}: re", positive=True)
    if not isinstance(s["times"], list) or not isinstance(s["heights"], list) or not s["times"]:
        raise SceneError(f"series {k}: times and heights must be non-empty lists")
    times = tuple(_number(t, f"series {k}: a time (s)", positive=True) for t in s["times"])
    heights = tuple(_number(h, f"series {k}: a height (m)") for h in s["heights"])
    if len(times) != len(heights):
        raise SceneError(f"series {k}: {len(times)} times but {len(heights)} heights")
    if any(later <= earlier for earlier, later in zip(times, times[1:], strict=False)):
        raise SceneError(
            f"series {k}: times must be strictly increasing (sorted, none twice), got "
            f"{brief(list(times))}"
        )
    if min(heights) < 0:
        raise SceneError(f"series {k}: heights must be >= 0 (m), got {min(heights)!r}")
    return Series(re, times, heights)


def _span(value, start: dict) -> float | dict:
    """The target file's ``span``: one factor > 1 for every fitted parameter, or a table
    of one for each of them."""
    if isinstance(value, dict):
        if set(value) != set(start):
            raise SceneError(
                f'"span" as a table needs one factor for each fitted parameter '
                f"({sorted(start)}), got {sorted(value)}"
            )
        return {n: _span(v, start) for n, v in value.items()}
    span = _number(value, "span", positive=True)
    if not span > 1:
        raise SceneError(f"span must be > 1 (a factor around the start), got {span}")
    return span


def _scene_keywords(scene, start: dict) -> None:
    """The target file's ``scene``: keywords of ``sphjax.scenes.vessel`` other than ``re``
    (each series gives it) and the fitted parameters (``fit`` gives their start)."""
    if not isinstance(scene, dict):
        raise SceneError('"scene" must be a table of sphjax.scenes.vessel keywords')
    taken = sorted({"re", *start} & set(scene))
    if taken:
        raise SceneError(
            f'"scene" sets {", ".join(taken)}, which each series ("re") or "fit" (the start '
            f'values) gives: drop it from "scene"'
        )


def _seeds(value) -> tuple[int, ...] | None:
    """The target file's ``seeds``: a count n (seeds 0..n-1) or a list of distinct seeds."""
    if value is None:
        return None
    seeds = list(range(value)) if isinstance(value, int) and not isinstance(value, bool) else value
    ok = (
        isinstance(seeds, list)
        and seeds
        and all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < 2**32 for k in seeds)
    )
    if not ok or len(set(seeds)) < len(seeds):
        raise SceneError(
            f'"seeds" must be a count >= 1 or a list of distinct whole numbers in [0, 2^32), '
            f"got {value!r}"
        )
    return tuple(seeds)


@dataclass(frozen=True)
class Targets:
    """What to fit and against what; ``Targets.load`` reads the JSON file of the CLI.

    ``scene``: keyword arguments of ``sphjax.scenes.vessel`` (Re comes from each series);
    ``start``: the fitted parameters and their starting values; the others keep the
    scene's values. ``observable``: the measure the heights are of (``make_loss``, default
    the robust height). ``tau``: temperature of the soft maximum (m, default dx / 4).
    ``span``: each fitted parameter stays within this factor of its start (one number, or
    a table of one per parameter). ``seeds``: with them, each target is the mean of one
    run per seed (``make_loss``). ``window``: truncate the gradient to segments of this
    length (s, ``make_loss``).
    """

    series: tuple[Series, ...]
    start: dict
    scene: dict = field(default_factory=dict)
    tau: float | None = None
    span: float | dict = 2.0
    observable: str = "robust_height"
    seeds: tuple[int, ...] | None = None
    window: float | None = None

    @classmethod
    def from_dict(cls, d: dict) -> Targets:
        if not isinstance(d, dict):
            raise SceneError(f"the targets are a JSON object, not {type(d).__name__}")
        keys = {"series", "fit", "scene", "tau", "span", "observable", "seeds", "window"}
        unknown = set(d) - keys
        if unknown:
            raise SceneError(f"unknown keys in the target file: {sorted(unknown)}")
        if not d.get("series") or not isinstance(d["series"], list):
            raise SceneError('the target file needs "series": [{"re", "times", "heights"}, ...]')
        if not d.get("fit") or not isinstance(d["fit"], dict):
            raise SceneError('the target file needs "fit": {"K_ad": start value, ...}')
        bad = set(d["fit"]) - set(FITTABLE)
        if bad:
            raise SceneError(f"cannot fit {sorted(bad)}: choose among {list(FITTABLE)}")
        start = {k: _number(v, f"start value of {k}", positive=True) for k, v in d["fit"].items()}
        series = [_series(s, k) for k, s in enumerate(d["series"])]
        span = _span(d.get("span", 2.0), start)
        tau, window = d.get("tau"), d.get("window")
        observable = d.get("observable", "robust_height")
        if observable not in observables.SMOOTH:
            raise SceneError(f"cannot fit {observable!r}: choose one of {observables.SMOOTH}")
        _scene_keywords(d.get("scene", {}), start)
        return cls(
            tuple(series),
            start,
            dict(d.get("scene", {})),
            None if tau is None else _number(tau, "tau", positive=True),
            span,
            observable,
            _seeds(d.get("seeds")),
            None if window is None else _number(window, "window (s)", positive=True),
        )

    @classmethod
    def load(cls, path) -> Targets:
        """The targets in the JSON file at ``path``; a file that cannot be read, is no JSON
        object or fails ``from_dict`` is refused (SceneError naming it)."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise SceneError(f"{path}: cannot read a JSON target file ({err})") from None
        if not isinstance(data, dict):
            raise SceneError(f"{path}: a target file is a JSON object, not {type(data).__name__}")
        try:
            return cls.from_dict(data)
        except SceneError as err:
            raise SceneError(f"{path}: {err}") from None

    def plan(self, limits: Limits | None = None) -> list[dict]:
        """Check every series before anything is built: its vessel (``scene_for``), its
        times whole numbers of steps, and the work of a run to its last time
        (``work.check``, against ``limits``); return the sizes, one per series."""
        sizes = []
        members = 1 if self.seeds is None else len(self.seeds)
        for s in self.series:
            scene = self.scene_for(s.re)
            gradients.target_steps(s.times, scene.dt)
            sizes.append(work.check(scene, max(s.times), None, members, limits))
        return sizes

    def to_dict(self) -> dict:
        return {
            "scene": self.scene,
            "series": [
                {"re": s.re, "times": list(s.times), "heights": list(s.heights)}
                for s in self.series
            ],
            "fit": self.start,
            "tau": self.tau,
            "span": self.span,
            "observable": self.observable,
            "seeds": None if self.seeds is None else list(self.seeds),
            "window": self.window,
        }

    def spans(self) -> dict:
        """Each fitted parameter's factor around its start (``span``)."""
        return {n: self.span[n] if isinstance(self.span, dict) else self.span for n in self.start}

    def bounds(self) -> np.ndarray:
        """log(span) of each fitted parameter, in ``start``'s order: u = log(theta /
        theta_start) stays within +-bounds."""
        return np.log([self.spans()[n] for n in self.start])

    def scene_for(self, re: float) -> Scene:
        """The vessel of one series, its pair lists and time step sized for the largest
        parameters the fit may reach (start x span). Refused where a fitted cutoff may
        reach r0 + smoothing (``check_cutoffs``)."""
        kw = dict(self.scene)
        spans = self.spans()
        kw.update({k: v * spans[k] for k, v in self.start.items()})
        # before the scene is built: its dt check would otherwise speak first (the springs
        # at the upper end set c0, ``scene.spring_scale``)
        smoothing = kw.get("smoothing", 0.0)
        hard = isinstance(smoothing, numbers.Real) and smoothing <= 0
        if hard and ({"d_ad", "d_ag"} & set(self.start)):
            raise SceneError(
                "d_ad / d_ag have no gradient with hard cutoffs: set scene.smoothing > 0 "
                "(e.g. 0.1 dx)"
            )
        scene = scenes.vessel(re=re, **kw)
        if {"d_ad", "d_ag", "r0"} & set(self.start):
            lowest = {n: self.start[n] / spans[n] for n in ("d_ad", "d_ag") if n in self.start}
            check_cutoffs(scene.params._replace(**lowest), "start / span")
        return scene

    def base_params(self, scene: Scene) -> Params:
        """The scene's parameters with the fitted ones at their start values (the scene
        holds the upper ends; the others are as given)."""
        return scene.params._replace(**self.start)


def check_cutoffs(params: Params, where: str = "") -> None:
    """Refuse a bond cutoff d_ad or d_ag at or below r0 + smoothing: the tapered spring
    K (r - r0) phi(r) (``platelets.taper``, phi = 1 up to d - w) then never holds a
    platelet beyond its rest length, no platelet adheres (or aggregates), and the loss is
    the flat one of no thrombus (SceneError saying what to change)."""
    r0, w = float(params.r0), float(params.smoothing)
    for name in ("d_ad", "d_ag"):
        d = float(getattr(params, name))
        if not d > r0 + w:
            at = f" ({where})" if where else ""
            raise SceneError(
                f"{name} = {d * 1e6:.4g} um{at} is at or below r0 + smoothing = "
                f"{r0 * 1e6:.4g} + {w * 1e6:.4g} um: no bond holds there (no thrombus, a "
                f"flat loss). Keep {name} above {(r0 + w) * 1e6:.4g} um: raise its start, "
                f"or narrow its span to below start / (r0 + smoothing)"
            )


class Objective:
    """The summed loss of several target series, its gradient, and overflow handling.

    ``value_and_grad(values)`` returns (L, dL/dtheta, heights per series), ``value(values)``
    (L, heights) by forward runs alone (``search``). A dry forward run at the start
    parameters sizes the pair lists; if a list overflows in a later run (the parameters
    moved the particles more), the run is repeated with more capacity (``grow``), which
    recompiles.
    """

    def __init__(self, targets: Targets, levels: int | None = None, limits: Limits | None = None):
        targets.plan(limits)
        self.targets, self.levels = targets, levels
        self.sims = [build(targets.scene_for(s.re)) for s in targets.series]
        self.params0 = [
            sim.check(targets.base_params(sim.scene)).asarrays(sim.dtype) for sim in self.sims
        ]
        self.extra = [
            capacity(sim, p, max(gradients.target_steps(s.times, sim.scene.dt)))
            for sim, p, s in zip(self.sims, self.params0, targets.series, strict=True)
        ]
        self._compile()

    def _compile(self):
        t = self.targets
        losses = [
            make_loss(
                sim, s.times, s.heights, t.observable, t.tau, self.levels, extra, t.seeds, t.window
            )
            for sim, s, extra in zip(self.sims, self.targets.series, self.extra, strict=True)
        ]
        self.fns = [jax.jit(jax.value_and_grad(f, has_aux=True)) for f in losses]
        self.forward = [jax.jit(f) for f in losses]  # compiled on first use, as fns

    def grow(self, k: int):
        self.extra[k] = self.sims[k].grow(self.extra[k])
        self._compile()

    def params(self, k: int, values: dict) -> Params:
        """Series k's parameters with the fitted ``values``; a cutoff at or below r0 +
        smoothing is refused (``check_cutoffs``)."""
        p = self.params0[k]
        check_cutoffs(p._replace(**values))
        return p._replace(**{n: jnp.asarray(v, p.K_ad.dtype) for n, v in values.items()})

    def _series(self, k: int, values: dict, gradient: bool, retries: int):
        """(L, aux, dL/dparams or None) of series k, re-run with more list room on overflow."""
        for _ in range(retries + 1):
            if gradient:
                (value, aux), g = self.fns[k](self.params(k, values))
            else:
                (value, aux), g = self.forward[k](self.params(k, values)), None
            if not bool(aux.overflow):
                break
            self.grow(k)
        else:
            raise PairOverflowError(
                f"series {k}: pair lists overflowed even with {self.extra[k]} extra "
                "slots per particle; the particles move far from their start (check the "
                "parameters for an unstable run)"
            )
        if bool(aux.starved):
            raise RuntimeError(
                "the inflow park ran dry during the fit: increase Geometry.reserve_columns"
            )
        fitted = [float(value), *(float(getattr(g, n)) for n in values if g is not None)]
        if not (bool(aux.finite) and all(map(math.isfinite, fitted))):
            raise FloatingPointError(
                f"series {k}: the loss or its gradient is not finite at {values}: the run "
                "is unstable there (reduce the span, or check the start values)"
            )
        return float(value), aux, g

    def value_and_grad(self, values: dict, retries: int = 4):
        """L and dL/dtheta (dict) at the fitted values ``values``; heights per series."""
        total, grad, heights = 0.0, dict.fromkeys(values, 0.0), []
        for k in range(len(self.sims)):
            value, aux, g = self._series(k, values, True, retries)
            total += value
            for n in values:
                grad[n] += float(getattr(g, n))
            heights.append(np.asarray(aux.values).tolist())
        return total, grad, heights

    def value(self, values: dict, retries: int = 4):
        """L at ``values`` by forward runs alone (no gradient); heights per series."""
        runs = [self._series(k, values, False, retries) for k in range(len(self.sims))]
        return sum(r[0] for r in runs), [np.asarray(r[1].values).tolist() for r in runs]


def standard_errors(fisher: np.ndarray) -> np.ndarray:
    """Standard errors of the log parameters, sqrt(diag(F^-1)) (the Cramer-Rao bound; a
    relative error for small values); inf along a direction the data do not determine
    (an eigenvalue below 1e-12 of the largest)."""
    w, v = np.linalg.eigh(fisher)
    keep = w > 1e-12 * max(float(w.max()), 1e-300)
    inverse = (v[:, keep] / w[keep]) @ v[:, keep].T
    err = np.sqrt(np.diag(inverse))
    undetermined = np.any(np.abs(v[:, ~keep]) > 1e-6, axis=1)
    return np.where(undetermined, np.inf, err)


class FitResult(NamedTuple):
    start: dict
    best: dict  # parameters at the lowest loss seen
    best_loss: float
    history: list  # one dict per iteration
    wall_s: float
    stopped: str  # why the loop ended


def fit(
    objective: Objective,
    iterations: int = 100,
    lr: float = 0.05,
    decay: float = 0.1,
    loss_tol: float = 1e-6,
    patience: int = 15,
    rel_improvement: float = 1e-3,
    progress: bool = True,
    record: Path | str | None = None,
    optimizer: optax.GradientTransformation | None = None,
    linesearch: bool = False,
) -> FitResult:
    """Gradient descent in u = log(theta / theta_start), u kept within +-log(span):
    ``optimizer`` (any optax transformation of the vector u), by default Adam with a
    cosine-decayed step size (lr to lr * decay over ``iterations``). With ``linesearch``
    the optimizer's update is a direction, along which a backtracking search by forward
    runs (``Objective.value``) takes the first of the steps 1, 1/2, 1/4, ... that lowers
    the loss by the Armijo condition (``backtrack``): what L-BFGS needs,
    ``fit(objective, optimizer=optax.lbfgs(linesearch=None), linesearch=True)``.

    ``objective`` is anything with ``targets`` (``start``, ``span``) and
    ``value_and_grad(values) -> (L, dL/dtheta, heights)`` (``Objective``). Stops when
    L < ``loss_tol`` (squared spacings), when the loss has not improved by a relative
    ``rel_improvement`` for ``patience`` iterations, or after ``iterations``. Every
    iteration (loss, parameters, gradient norm in u, heights, wall time) is appended to
    ``record`` (JSON) as it finishes.
    """
    start = dict(objective.targets.start)
    names = list(start)
    bound = jnp.asarray(objective.targets.bounds())
    schedule = optax.cosine_decay_schedule(lr, iterations, alpha=decay)
    opt = optax.adam(schedule) if optimizer is None else optimizer
    u = jnp.zeros(len(names))
    state = opt.init(u)
    history, best, best_loss, since = [], dict(start), math.inf, 0
    t0 = time.perf_counter()
    stopped = "iterations"
    for it in range(iterations):
        values = {n: start[n] * math.exp(float(u[i])) for i, n in enumerate(names)}
        value, grad, heights = objective.value_and_grad(values)
        g_u = jnp.asarray([grad[n] * values[n] for n in names])  # chain rule through exp
        gnorm = float(jnp.linalg.norm(g_u))
        row = {
            "iteration": it,
            "loss": value,
            "params": values,
            "grad_norm": gnorm,
            "grad_u": dict(zip(names, map(float, g_u), strict=True)),
            "heights": heights,
            "wall_s": time.perf_counter() - t0,
        }
        history.append(row)
        if record is not None:
            owned.write_json(record, {"history": history})
        if progress:
            shown = " ".join(f"{n}={v:.4g}" for n, v in values.items())
            print(f"fit {it:4d}  loss {value:.4e}  |g| {gnorm:.3e}  {shown}", flush=True)
        if value < best_loss * (1 - rel_improvement):
            since = 0
        else:
            since += 1
        if value < best_loss:
            best, best_loss = values, value
        if value < loss_tol:
            stopped = f"loss below {loss_tol:g}"
            break
        if since >= patience:
            stopped = f"no {rel_improvement:g} relative improvement in {patience} iterations"
            break
        updates, state = opt.update(g_u, state, u)
        target = jnp.clip(optax.apply_updates(u, updates), -bound, bound)
        if linesearch:  # the forward runs of the search are counted on this row
            target, row["line_search_runs"] = backtrack(objective, start, u, value, g_u, target)
        u = target
    if record is not None:
        owned.write_json(record, {"history": history})
    return FitResult(start, best, best_loss, history, time.perf_counter() - t0, stopped)


def backtrack(objective, start: dict, u, value: float, g_u, target, c: float = 1e-4, halvings=10):
    """(the accepted point, forward runs): the first of u + (target - u) / 2^k, k = 0, 1, ...,
    ``halvings``, whose loss lies below value + c g.(step) (Armijo); the last tried if
    none does (the loop's patience then ends a fit that cannot descend)."""
    names = list(start)
    for k in range(halvings + 1):
        step = (target - u) / 2**k
        values = {n: start[n] * math.exp(float(u[i] + step[i])) for i, n in enumerate(names)}
        trial, _ = objective.value(values)
        if trial <= value + c * float(jnp.dot(g_u, step)):
            break
    return u + step, k + 1


def search(
    objective: Objective,
    evaluations: int = 200,
    sigma: float = 0.3,
    seed: int = 1,
    loss_tol: float = 1e-6,
    progress: bool = True,
    record: Path | str | None = None,
    resume: Sequence[dict] = (),
) -> FitResult:
    """A derivative-free fit: CMA-ES (Hansen & Ostermeier 2001; the ``cma`` package, the
    extra ``sphjax[cma]``) over the same u = log(theta / theta_start) within +-log(span) as
    ``fit``, from u = 0 with step ``sigma``, by forward runs alone (``Objective.value``).
    Stops when L < ``loss_tol``, after ``evaluations`` runs (a generation is finished), or
    when CMA-ES itself stops. One history row per run, as ``fit``'s.

    ``resume``: the history of an earlier search with the same objective, ``sigma`` and
    ``seed`` (what ``record`` kept: whole generations), which goes on where it stopped. Its
    generations are replayed, not run: the same seed asks for the same points, and each is
    told its recorded loss (a point that differs raises ``ValueError``). CMA-ES draws from
    numpy's global generator, which it seeds; an objective that draws from it as well
    cannot be resumed (sphjax's draw from their own).

    The reported thrombus measures are piecewise constant where the same platelets stay
    members, so a gradient can be 0 on a loss far from its minimum; this search crosses
    such plateaus (``docs/fitting.md``, "Against CMA-ES")."""
    try:
        import cma
    except ImportError:
        raise ImportError(
            'the derivative-free fit needs the cma package: pip install -e ".[cma]"'
        ) from None
    start = dict(objective.targets.start)
    names = list(start)
    bound = objective.targets.bounds()
    if not isinstance(objective.targets.span, dict):  # one bound for all, as cma takes it
        bound = float(bound[0])
    options = {"bounds": [-bound, bound], "seed": seed, "verbose": -9, "maxfevals": evaluations}
    es = cma.CMAEvolutionStrategy(np.zeros(len(names)), sigma, options)
    history, stopped = [], "evaluations"
    t0 = time.perf_counter() - (resume[-1]["wall_s"] if resume else 0.0)
    while len(history) < evaluations and not es.stop():
        us = es.ask()
        losses = []
        for u in us:
            values = {n: start[n] * math.exp(float(u[i])) for i, n in enumerate(names)}
            if len(history) < len(resume):
                row = _replayed(resume[len(history)], values)
                losses.append(row["loss"])
                history.append(row)
                continue
            value, heights = objective.value(values)
            losses.append(value)
            row = {"iteration": len(history), "loss": value, "params": values}
            history.append(row | {"heights": heights, "wall_s": time.perf_counter() - t0})
            if progress:
                shown = " ".join(f"{n}={v:.4g}" for n, v in values.items())
                print(f"search {row['iteration']:4d}  loss {value:.4e}  {shown}", flush=True)
        es.tell(us, losses)
        if record is not None:
            owned.write_json(record, {"history": history})
        if min(losses) < loss_tol:
            stopped = f"loss below {loss_tol:g}"
            break
    else:
        if es.stop():
            stopped = "CMA-ES: " + ", ".join(es.stop())
    best_row = min(history, key=lambda r: r["loss"])
    wall = time.perf_counter() - t0
    return FitResult(start, best_row["params"], best_row["loss"], history, wall, stopped)


def read_history(path) -> list[dict]:
    """The rows of a fit's or search's history file (``record``): sphjax's JSON object
    ``{"sphjax": version, "history": [...]}``, or the plain list written before the mark;
    a file that cannot be read or holds no list of rows is refused (SceneError naming it)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SceneError(f"cannot read the history {path} ({err})") from None
    rows = data.get("history") if isinstance(data, dict) else data
    if not isinstance(rows, list) or not all(_row(r) for r in rows):
        raise SceneError(f"{path} is not a fit history (a list of rows: iteration, loss, params)")
    return rows


def _row(row) -> bool:
    """Whether ``row`` is a history row: its iteration, loss and parameters by name."""
    return (
        isinstance(row, dict)
        and isinstance(row.get("iteration"), int)
        and isinstance(row.get("loss"), (int, float))
        and isinstance(row.get("params"), dict)
        and all(isinstance(v, (int, float)) for v in row["params"].values())
    )


def _replayed(row: dict, values: dict) -> dict:
    """A resumed search's recorded ``row``, checked to be the point it asks for now."""
    if row["params"].keys() != values.keys() or any(
        not math.isclose(row["params"][n], v, rel_tol=1e-9) for n, v in values.items()
    ):
        raise SceneError(
            f"the resumed history's evaluation {row['iteration']} was at {row['params']}, "
            f"but this search asks for {values}: resume only the history of a search with "
            "the same targets (start, span), sigma and seed, and an objective that leaves "
            "numpy's global random generator alone"
        )
    return row
