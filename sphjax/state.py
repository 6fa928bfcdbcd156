"""The two pytrees a simulation is made of: the evolving State and the fitted Params.

Everything a user may differentiate or sweep over lives in ``Params``; the step closes over
nothing that a user would want to change between runs of the same compiled program.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

Array = jnp.ndarray

# Particle kinds. A particle keeps its index for the whole run; inflow recycling changes kind.
FLUID, WALL, INLET, OUTLET, RESERVE = 0, 1, 2, 3, 4
KIND_NAMES = {FLUID: "fluid", WALL: "wall", INLET: "inlet", OUTLET: "outlet", RESERVE: "reserve"}


class Params(NamedTuple):
    """Physical parameters that a user may fit, sweep or differentiate.

    Every field is a scalar (``body_force`` a 2-vector), in the units of its comment, or
    under ``sweep`` an array of those with a leading axis of B members (``sweep.stack``).

    K_ad and K_ag are spring stiffnesses per unit particle mass (1/s^2): the spring
    acceleration is K (|r| - r0) n (paper Eqs. 6-7). This is the only reading of the
    paper's 9.0e9 and 4.5e9 under which its dt = 5e-7 s is stable (omega = sqrt(K)).
    ``smoothing`` w (m) tapers each hard cutoff |r| <= d over d - w < |r| < d by the
    smoothstep phi = S((d - |r|) / w), S(u) = u^2 (3 - 2 u): 1 up to d - w, 0 from d on
    (``platelets.taper``); 0 gives the paper's hard rules. ``tau_act`` (s) delays
    activation: a platelet triggered by contact (the injury within d_ad, an activated
    platelet within d_ag) becomes activated, and adhesive, only ``tau_act`` after its first
    contact (``platelets``); 0 gives the paper's instantaneous activation. Under the
    agonist rule (``Platelets.activation``) the trigger is the injury or the agonist, and
    it must be held for ``tau_act`` (``agonist.hold``).
    ``pulse_amplitude`` a and ``pulse_period`` T (s) make the drive pulsatile: the body
    force and the inlet's mean velocity are multiplied by g(t) = 1 + a sin(2 pi t / T)
    (``drive.pulse``); T = 0 is steady.
    ``diffusivity``, ``release_rate``, ``release_dose``, ``decay``, ``c_act`` and ``c_width``
    are the agonist's (``agonist``), read only by a scene that carries one
    (``Platelets.agonist``).
    """

    body_force: tuple | Array = (0.0, 0.0)  # m/s^2, acts on fluid particles
    inlet_velocity: float | Array = 0.0  # m/s, uniform inflow
    wall_velocity: float | Array = 0.0  # m/s, x velocity of the upper wall (Couette)
    K_ad: float | Array = 9.0e9  # 1/s^2
    K_ag: float | Array = 4.5e9  # 1/s^2
    d_ad: float | Array = 3.0e-6  # m
    d_ag: float | Array = 3.0e-6  # m
    r0: float | Array = 2.0e-6  # m
    smoothing: float | Array = 0.0  # m
    tau_act: float | Array = 0.0  # s, activation delay after a platelet's first contact
    pulse_amplitude: float | Array = 0.0  # relative amplitude a of the drive's waveform
    pulse_period: float | Array = 0.0  # s, period T of the drive's waveform; 0 = steady
    diffusivity: float | Array = 2.57e-10  # m^2/s, the agonist's D (ADP in plasma)
    release_rate: float | Array = 0.0  # mol/s released by an activated platelet
    release_dose: float | Array = 2.4e-17  # mol released by a platelet as it is activated
    decay: float | Array = 0.0  # 1/s, the agonist's first-order decay rate
    c_act: float | Array = 2.0e-3  # mol/m^3, the agonist that activates a platelet
    c_width: float | Array = 0.0  # mol/m^3, the agonist rule's taper above c_act; 0 = hard

    def asarrays(self, dtype=None) -> Params:
        """The same parameters as JAX arrays (what the step consumes)."""
        return Params(*(jnp.asarray(p, dtype=dtype) for p in self))


class State(NamedTuple):
    """Everything that evolves, for N particles in 2 dimensions (SI units).

    ``bsum``, ``moment`` and ``grad_rho`` are pair sums taken in the previous step's pass and
    used in this one (boundary extrapolation, the Bonet-Kulasegaram matrix, density
    diffusion): positions move by ~1e-4 of a spacing per step, so the lag is far below the
    discretisation error and saves a second pass over all pairs.

    Attributes:
        x: (N, 2) positions, m.
        v: (N, 2) velocities, m/s.
        rho: (N,) densities, kg/m^3.
        acc: (N, 2) accelerations of the last pass, m/s^2.
        drho: (N,) density rates of the last pass, kg/m^3/s.
        bsum: (N, 6) [sum W, sum W p, sum W rho x_ab (2), sum W v (2)] over the fluid
            neighbours, for the boundary particles (a fluid particle's pairs with fluid
            skip it: partial sums there).
        moment: (N, 3) [Mxx, Mxy, Myy] of the Bonet-Kulasegaram matrix.
        grad_rho: (N, 2) sum_b V_b (rho_b - rho_a) grad_a W_ab (delta-SPH; else zero).
        kind: (N,) int32, one of FLUID, WALL, INLET, OUTLET, RESERVE.
        platelet: (N,) bool.
        activation: (N,) in [0, 1]; 1 = an activated platelet.
        hops: (N,) int32, bonds between this platelet and the injury along the shortest
            chain of bonds (0 = adhered), LINK_CAP where none; relaxed once per step
            (``platelets.link``).
        linked_since: (N,) the time since when hops < LINK_CAP without a break, s; inf if
            not linked.
        contact: (N,) the time of the platelet's first trigger, s; inf if none
            (``tau_act``).
        t: () simulated time, s.
        step: () int, steps taken.
        seed: () uint32, the run's key for its platelet draws (``draws``).
        body: (N,) int32, the anchor of the particle's platelet body, N for plasma
            (``bodies``; None where a platelet is one particle).
        offset: (N, 2) a member's offset in its body's frame, m (None as ``body``).
        agonist: (N,) the agonist's concentration c, mol/m^3 (``agonist``; None where the
            scene carries none).
        budget: (3,) [released, decayed, out] since t = 0, mol (None as ``agonist``).
        dosed: (N,) the activation a platelet's dose was released for (None as
            ``agonist``).
    """

    x: Array
    v: Array
    rho: Array
    acc: Array
    drho: Array
    bsum: Array
    moment: Array
    grad_rho: Array
    kind: Array
    platelet: Array
    activation: Array
    hops: Array
    linked_since: Array
    contact: Array
    t: Array
    step: Array
    seed: Array
    body: Array | None = None
    offset: Array | None = None
    agonist: Array | None = None
    budget: Array | None = None
    dosed: Array | None = None
