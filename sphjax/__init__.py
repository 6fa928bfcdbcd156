"""sphjax: differentiable weakly compressible SPH for low-Reynolds blood flow.

    scene = sphjax.scenes.vessel(re=0.01)              # or sphjax.config.load("scene.toml")
    result = sphjax.simulate(scene, t_end=0.2, out="runs/a")
    result.observables                                 # one dict per output (t, height, ...)
    sphjax.plot.snapshot(result.state, result.sim.layout, "snap.png")
    traj = sphjax.io.load("runs/a")                    # the trajectory, as numpy arrays
    sphjax.animate.animate("runs/a", "runs/a/run.gif")

``plot``, ``animate`` and ``validate`` load matplotlib, so they are imported on first use.
"""

import importlib

import jax

jax.config.update("jax_enable_x64", True)

from sphjax import config, ensemble, io, scenes  # noqa: E402
from sphjax.runner import Result, simulate  # noqa: E402
from sphjax.scene import (  # noqa: E402
    Fluid,
    Geometry,
    Numerics,
    Platelets,
    Scales,
    Scene,
    SceneError,
)
from sphjax.simulation import NonFiniteError, Simulation, build  # noqa: E402
from sphjax.state import Params, State  # noqa: E402
from sphjax.sweep import sweep  # noqa: E402

__all__ = [
    "Fluid",
    "Geometry",
    "NonFiniteError",
    "Numerics",
    "Params",
    "Platelets",
    "Result",
    "Scales",
    "Scene",
    "SceneError",
    "Simulation",
    "State",
    "build",
    "config",
    "ensemble",
    "io",
    "scenes",
    "simulate",
    "sweep",
]


_LAZY = ("animate", "plot", "validate")


def __getattr__(name):
    if name in _LAZY:
        return importlib.import_module(f"sphjax.{name}")
    raise AttributeError(f"module 'sphjax' has no attribute {name!r}")
