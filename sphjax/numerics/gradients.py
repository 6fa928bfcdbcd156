"""Reverse-mode gradients through long simulations: nested checkpointed scans.

Reverse mode needs every intermediate of the forward run. Stored step by step, that is
tens of carries per step (the per-pair arrays of the pass: 46 GiB at 1,000 steps of 6,120
particles), and on a CPU writing and re-reading them costs more
than recomputing them (measured: 5.2 against 2.8 ms per step for 249 particles).
``nested(step, n, levels)`` therefore wraps every step in ``jax.checkpoint`` (its VJP
re-runs the step from its input carry) and, above that, splits the n steps into blocks of
blocks (``levels`` deep), each block checkpointed too (Griewank's recursive checkpointing
in its simplest uniform form): the forward pass keeps only the carry at the start of each
block, and the backward pass re-runs a block forward when it needs its inside. With
blocks of b = n^(1/L) steps at each of L levels, about L b carries are held at once and
each step runs forward L + 1 times, then backward once. ``auto_levels`` picks the fewest
levels whose carries fit a memory budget (one level, a carry per step, where they fit).

``rollout`` adds observations at chosen steps (the carry holds a small array of them, and
an observation is taken only at those steps, under ``lax.cond``), and with a ``window``
truncates the gradient to the last steps before the end; ``observed_run`` is a
simulation's run from its parameters, observed at target times, with the checks that say
whether its values can be trusted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics import native
from sphjax.numerics.integrate import Carry
from sphjax.scene import SceneError
from sphjax.state import State

Array = jnp.ndarray
Step = Callable  # (carry, params) -> carry
# a checkpointed step keeps the results of the compiled kernels (``native.KEPT``), so that
# its backward pass re-runs only the XLA part of the step
KEEP = jax.checkpoint_policies.save_only_these_names(native.KEPT)


def block_size(n: int, levels: int) -> int:
    """The inner block of ``n`` steps at ``levels`` levels: about n^((L-1)/L), a divisor
    of n when one lies within a factor 1.5 of that (no remainder to compile separately)."""
    ideal = n ** ((levels - 1) / levels)
    lo, hi = max(1, math.floor(ideal / 1.5)), min(n, math.ceil(ideal * 1.5))
    divisors = [b for b in range(lo, hi + 1) if n % b == 0]
    if divisors:
        return min(divisors, key=lambda b: abs(math.log(b / ideal)))
    return max(1, round(ideal))


def carry_bytes(carry) -> int:
    """The size of a carry (arrays or tracers), in bytes."""
    return sum(a.size * a.dtype.itemsize for a in jax.tree_util.tree_leaves(carry))


def auto_levels(n: int, carry_size: int, budget: int = 2**28) -> int:
    """The fewest levels L whose held carries, about L n^(1/L) of ``carry_size`` bytes,
    fit in ``budget`` bytes (256 MiB): fewer levels, fewer forward re-runs."""
    levels = 1
    while levels < 8 and levels * math.ceil(n ** (1 / levels)) * carry_size > budget:
        levels += 1
    return levels


def nested(step: Step, n: int, levels: int | None = None) -> Step:
    """``run(carry, params)``: ``n`` applications of ``step``, checkpointed ``levels`` deep
    (None: ``auto_levels`` for the carry it is given).

    Level 1 is a scan over single checkpointed steps (each step keeps only its input carry
    for the backward pass); level L scans checkpointed blocks of level L - 1.
    """
    if levels is None:
        return lambda carry, params: nested(step, n, auto_levels(n, carry_bytes(carry)))(
            carry, params
        )
    if n <= 0:
        return lambda carry, params: carry
    if levels <= 1 or n <= 2:
        one = jax.checkpoint(step, policy=KEEP)

        def run_steps(carry, params):
            return jax.lax.scan(lambda c, _: (one(c, params), None), carry, length=n)[0]

        return run_steps
    b = block_size(n, levels)
    q, r = divmod(n, b)
    block = jax.checkpoint(nested(step, b, levels - 1))
    rest = nested(step, r, levels - 1)

    def run_blocks(carry, params):
        carry = jax.lax.scan(lambda c, _: (block(c, params), None), carry, length=q)[0]
        return rest(carry, params)

    return run_blocks


def rollout(
    step: Step,
    observe: Callable,
    at_steps: Sequence[int],
    levels: int | None = None,
    window: int | None = None,
) -> Callable:
    """``run(carry, params) -> (carry, obs)``: advance to the last of ``at_steps`` (step
    counts from the carry's start, increasing, > 0) and return ``observe(state, params)``
    (a scalar) at each of them.

    Memory grows like ``levels`` n^(1/levels) carries (``nested``); the observation costs
    nothing at steps where none is asked (``lax.cond`` runs one branch, forward and
    backward).

    ``window``: truncated backpropagation. The run is cut into segments of ``window`` steps
    that end at the last observation, and no gradient crosses a cut: the state at a cut
    counts as given, so an observation's gradient is that of the steps since the cut
    before it (all ``window`` of them for the last one), with the parameters' effect on
    the earlier run dropped (``cut``). The values are unchanged; None: no cut.
    """
    at = np.asarray(at_steps, dtype=np.int64)
    if at.ndim != 1 or len(at) == 0 or np.any(at <= 0) or np.any(np.diff(at) <= 0):
        raise ValueError(
            f"observation steps must be positive and strictly increasing, got {at.tolist()}: "
            "give target times that are distinct multiples of dt after t = 0"
        )
    if window is not None and window <= 0:
        raise ValueError(f"window must be a positive number of steps, got {window}")
    marks = jnp.asarray(at, dtype=jnp.int32)
    last = int(at[-1])

    def step_and_observe(c, params):
        carry, obs, taken = c
        carry = step(carry, params)
        taken = taken + 1
        hit = marks == taken
        obs = jax.lax.cond(
            jnp.any(hit),
            lambda o: jnp.where(hit, observe(carry.state, params), o),
            lambda o: o,
            obs,
        )
        if window is not None:
            carry = cut(carry, (taken < last) & ((last - taken) % window == 0))
        return carry, obs, taken

    advance = nested(step_and_observe, last, levels)

    def run(carry, params):
        obs0 = jnp.zeros(len(at), carry.state.x.dtype)
        carry, obs, _ = advance((carry, obs0, jnp.int32(0)), params)
        return carry, obs

    return run


def cut(tree, where: Array):
    """``tree`` with its gradient stopped where ``where`` holds (a traced bool): its values
    pass unchanged, and no cotangent flows back through it."""

    def one(a):
        if not jnp.issubdtype(a.dtype, jnp.inexact):
            return a
        return jnp.where(where, jax.lax.stop_gradient(a), a)

    return jax.tree.map(one, tree)


def plain(step: Step, n: int) -> Step:
    """``n`` steps in one scan, no checkpointing: the forward run that gradients are
    compared with (and the reverse mode that stores everything)."""

    def run(carry, params):
        return jax.lax.scan(lambda c, _: (step(c, params), None), carry, length=n)[0]

    return run


def target_steps(times: Sequence[float], dt: float) -> list[int]:
    """Target times as step counts; each must be a whole number of steps."""
    steps = []
    for t in times:
        n = round(t / dt)
        if n <= 0 or abs(n * dt - t) > 1e-6 * dt * max(n, 1):
            raise SceneError(
                f"target time {t:g} s is not a positive whole number of steps dt = {dt:g} s: "
                f"use {max(n, 1) * dt:g} s"
            )
        steps.append(n)
    return steps


def overflowed(carry: Carry) -> Array:
    """() bool: a pair list of the carry overflowed (pairs were missing, values are wrong)."""
    over = carry.pairs.overflow
    if carry.platelet_pairs is not None:
        over = over | carry.platelet_pairs.overflow
    return over


def finite(params, values, state) -> Array:
    """() bool: every parameter, value and the state's x, v, rho are finite: a run that went
    non-finite must not yield a plausible value (its gradient would be NaN)."""
    leaves = [*jax.tree.leaves(params), values, state.x, state.v, state.rho]
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in leaves]))


class Observed(NamedTuple):
    """A run observed at its target times."""

    values: Array  # (K,) the observation at each target time
    final: Carry  # the carry at the last target time
    overflow: Array  # () bool: a pair list overflowed (the values are wrong)
    finite: Array  # () bool: the params, the values and the final state are finite


def observed_fn(
    sim, observe: Callable, times: Sequence[float], levels=None, window: int | None = None
) -> Callable:
    """``observed(params, drawn, pairs, platelet_pairs) -> Observed``: ``sim`` from its
    initial state at ``params`` with the platelet placement and inflow draws of ``drawn``
    (a ``Simulation.initial_state``), on the given pair lists, primed and advanced to each of
    ``times`` (s, whole numbers of dt), where ``observe(state, params)`` (a scalar) is taken;
    pure and differentiable through the whole run, or within segments of ``window`` steps
    (truncated backpropagation, ``rollout``). Every seed's inputs from ``seeded`` have the
    same shapes, so one compiled program serves them all."""
    run = rollout(sim.parts.step, observe, target_steps(times, sim.scene.dt), levels, window)

    def observed(params, drawn: State, pairs, platelet_pairs) -> Observed:
        state = sim.initial_state(params)._replace(
            platelet=drawn.platelet, body=drawn.body, offset=drawn.offset, seed=drawn.seed
        )
        state = sim.parts.prime(state, pairs, platelet_pairs, params)
        carry, values = run(Carry(state, pairs, platelet_pairs, jnp.asarray(False)), params)
        return Observed(values, carry, overflowed(carry), finite(params, values, carry.state))

    return observed


def seeded(sim, seeds: Sequence[int], extra: int = 0) -> list[tuple]:
    """(drawn, pairs, platelet_pairs) of each seed: its initial state and pair lists, every
    seed's lists of the sizes of the largest (with ``extra`` more slots per particle)."""
    drawn = [sim.initial_state(seed=int(s)) for s in seeds]
    sizes = [sim.capacities(Carry(d, *sim.allocate(d, extra), None)) for d in drawn]
    largest = jax.tree.map(max, *sizes) if len(sizes) > 1 else sizes[0]
    return [(d, *sim.allocate(d, capacities=largest)) for d in drawn]


def observed_run(
    sim,
    observe: Callable,
    times: Sequence[float],
    levels=None,
    extra: int = 0,
    seeds: Sequence[int] | None = None,
    window: int | None = None,
):
    """``run(params) -> Observed``: ``observed_fn`` on the scene's own placement, with its
    pair lists allocated once, at the scene's parameters, with ``extra`` more slots per
    particle (``fit.capacity`` finds how many a run needs); gradients within segments of
    ``window`` steps (``rollout``; None: through the whole run).

    With ``seeds``, one run per seed (``seeded``), in turn within one program
    (``jax.lax.map``): every field of the ``Observed`` gains a leading seed axis. In turn,
    not ``jax.vmap``: batched, the members of the paper's vessel took 9.4x longer per step
    (4.0 against 0.43 ms, ``experiments/ensemble_loss_bench.py``), with the same values."""
    observed = observed_fn(sim, observe, times, levels, window)
    if seeds is None:
        drawn = sim.initial_state()
        lists = sim.allocate(drawn, extra)
        return lambda params: observed(params, drawn, *lists)
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *seeded(sim, seeds, extra))
    return lambda params: jax.lax.map(lambda inputs: observed(params, *inputs), stacked)
