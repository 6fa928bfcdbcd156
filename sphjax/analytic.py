"""Analytic solutions for validation (Morris, Fox & Zhu 1997; Taylor-Green)."""

from __future__ import annotations

import numpy as np


def poiseuille(y, t, width, force, nu, terms: int = 200):
    """Start-up of plane Poiseuille flow (Morris, Fox & Zhu 1997, Eq. 21)."""
    y = np.asarray(y, float)
    u = force / (2 * nu) * y * (width - y)
    n = np.arange(terms)[:, None]
    k = (2 * n + 1) * np.pi / width
    series = 4 * force * width**2 / (nu * np.pi**3 * (2 * n + 1) ** 3) * np.sin(k * y)
    return u - np.sum(series * np.exp(-(k**2) * nu * t), axis=0)


def couette(y, t, width, velocity, nu, terms: int = 200):
    """Start-up of plane Couette flow, upper plate moving at ``velocity`` (Morris et al. 1997)."""
    y = np.asarray(y, float)
    n = np.arange(1, terms + 1)[:, None]
    k = n * np.pi / width
    series = 2 * velocity / (n * np.pi) * (-1.0) ** n * np.sin(k * y) * np.exp(-(k**2) * nu * t)
    return velocity * y / width + np.sum(series, axis=0)


def taylor_green_decay_rate(side, nu):
    """Kinetic energy of the Taylor-Green vortex decays as exp(-rate t), rate = 16 pi^2 nu / side^2."""
    return 16 * np.pi**2 * nu / side**2


def l2_rel(u_sim, u_exact) -> float:
    """Relative L2 error sqrt(sum (u - u_ex)^2 / sum u_ex^2)."""
    u_sim, u_exact = np.asarray(u_sim), np.asarray(u_exact)
    return float(np.sqrt(np.sum((u_sim - u_exact) ** 2) / np.sum(u_exact**2)))
