"""sphjax: differentiable weakly compressible SPH for low-Reynolds blood flow.

    scene = sphjax.scenes.vessel(re=0.01)              # or sphjax.config.load("scene.toml")
    result = sphjax.simulate(scene, t_end=0.2, out="runs/a")
    result.observables                                 # one dict per output (t, height, ...)
    sphjax.plot.snapshot(result.state, result.sim.layout, "snap.png")
    traj = sphjax.io.load("runs/a")                    # the trajectory, as numpy arrays
    sphjax.animate.animate("runs/a", "runs/a/run.gif")

Importing sphjax switches JAX to 64-bit floats (``jax_enable_x64``) for the whole process:
the solver's defaults are float64 (a scene may ask for float32, ``Numerics.dtype``). JAX
itself, and every module named below, is imported on first use, so ``import sphjax`` and
``sphjax --help`` start at once.
"""

import importlib
import os
import sys
import types

if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    os.environ["JAX_ENABLE_X64"] = "true"  # read by jax when it is first imported

_NAMES = {
    "Fluid": "sphjax.scene",
    "Geometry": "sphjax.scene",
    "Numerics": "sphjax.scene",
    "Platelets": "sphjax.scene",
    "Scales": "sphjax.scene",
    "Scene": "sphjax.scene",
    "SceneError": "sphjax.scene",
    "NonFiniteError": "sphjax.simulation",
    "Simulation": "sphjax.simulation",
    "build": "sphjax.simulation",
    "Params": "sphjax.state",
    "State": "sphjax.state",
    "Result": "sphjax.runner",
    "simulate": "sphjax.runner",
}
_MODULES = ("animate", "config", "ensemble", "fit", "io", "observables", "plot", "scenes")
_MODULES += ("validate",)

__all__ = sorted([*_NAMES, *_MODULES, "sweep"])


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    try:  # any submodule: sphjax.state, sphjax.kernels, ...
        return importlib.import_module(f"sphjax.{name}")
    except ModuleNotFoundError as e:
        if e.name != f"sphjax.{name}":
            raise
        raise AttributeError(f"module 'sphjax' has no attribute {name!r}") from None


def __dir__():
    return __all__


class _Package(types.ModuleType):
    """``sphjax.sweep`` is the function of the module ``sphjax.sweep``; the import system,
    which records a loaded submodule as an attribute of its package, must not replace it."""

    @property
    def sweep(self):
        return importlib.import_module("sphjax.sweep").sweep

    @sweep.setter
    def sweep(self, module):
        pass


sys.modules[__name__].__class__ = _Package
