"""How it is integrated: the time step, the pair lists, the compiled kernels and gradients.

``integrate`` (the step from the terms a scene needs), ``lattice`` (the initial placement),
``neighbors`` (pair lists on jax-md), ``backend`` (XLA or compiled loops), ``native`` (the C++
kernels through the XLA FFI, sources in ``csrc/``), ``jax_private`` (the private JAX it needs),
``gradients`` (reverse mode through long runs), ``draws`` (counter-based random numbers).
"""

from sphjax import _lazy

__getattr__ = _lazy(__name__)
