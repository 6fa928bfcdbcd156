"""sphjax: differentiable weakly compressible SPH for low-Reynolds blood flow.

    scene = sphjax.scenes.vessel(re=0.01)              # or sphjax.config.load("scene.toml")
    result = sphjax.simulate(scene, t_end=0.2, out="runs/a")
    result.observables                                 # one dict per output (t, height, ...)
    sphjax.plot.snapshot(result.state, result.sim.layout, "snap.png")
    traj = sphjax.io.load("runs/a")                    # the trajectory, as numpy arrays
    sphjax.animate.animate("runs/a", "runs/a/run.gif")

The package has four rooms beside the scene (``sphjax.scene``, ``sphjax.state``,
``sphjax.scenes``) and the command line (``sphjax.cli``): ``sphjax.physics`` (what is
simulated), ``sphjax.numerics`` (how it is integrated), ``sphjax.running`` (runs, batches,
studies and their files) and ``sphjax.analysis`` (the thrombus, statistics, fits, figures);
each room's docstring lists its modules. Every module is also reachable by its own name
(``sphjax.ensemble`` is ``sphjax.analysis.ensemble``).

Importing sphjax switches JAX to 64-bit floats (``jax_enable_x64``) for the whole process:
the solver's defaults are float64 (a scene may ask for float32, ``Numerics.dtype``). JAX
itself, and every module named below, is imported on first use, so ``import sphjax`` and
``sphjax --help`` start at once.
"""

import importlib
import os
import sys

if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    os.environ["JAX_ENABLE_X64"] = "true"  # read by jax when it is first imported

_HOMES = {  # each module's room (``sphjax.physics``, ``numerics``, ``running``, ``analysis``)
    "physics": "agonist bodies drive fluid inflow kernels lumen platelets steric walls",
    "numerics": "backend draws gradients integrate jax_private lattice native neighbors",
    "running": "cluster config io owned reads runner simulation study sweep work xdmf",
    "analysis": "analytic animate design diagnostics ensemble events fit observables plot "
    "posterior simulator validate",
}
_MODULE = {m: f"sphjax.{room}.{m}" for room, ms in _HOMES.items() for m in ms.split()}
_NAMES = {
    "Fluid": "sphjax.scene",
    "Geometry": "sphjax.scene",
    "Numerics": "sphjax.scene",
    "Platelets": "sphjax.scene",
    "Scales": "sphjax.scene",
    "Scene": "sphjax.scene",
    "SceneError": "sphjax.scene",
    "NonFiniteError": "sphjax.running.simulation",
    "Simulation": "sphjax.running.simulation",
    "build": "sphjax.running.simulation",
    "Params": "sphjax.state",
    "State": "sphjax.state",
    "Result": "sphjax.running.runner",
    "simulate": "sphjax.running.runner",
    "sweep": "sphjax.running.sweep",
    "re_sweep": "sphjax.running.sweep",
}
_MODULES = ("animate", "config", "ensemble", "fit", "io", "observables", "plot", "validate")

__all__ = sorted([*_NAMES, *_MODULES, "scenes"])


def _lazy(package: str):
    """A package's ``__getattr__``: its modules imported on first use."""

    def attribute(name):
        try:
            return importlib.import_module(f"{package}.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"{package}.{name}":
                raise
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None

    return attribute


_own = _lazy(__name__)


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    if name in _MODULE:  # a module by its short name: sphjax.ensemble, sphjax.bodies, ...
        return importlib.import_module(_MODULE[name])
    return _own(name)  # a module of the top floor or a room: sphjax.state, sphjax.physics


def __dir__():
    return __all__
