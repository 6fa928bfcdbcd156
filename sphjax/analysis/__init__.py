"""What a run shows: the thrombus and its statistics, fits, validation and figures.

``observables`` and ``events`` (the thrombus per output and per event), ``diagnostics``
(a state's health), ``ensemble`` (statistics over seeds), ``fit``, ``simulator``, ``design``
and ``posterior`` (calibrating the parameters), ``validate`` and ``analytic`` (the analytic
cases), ``plot`` and ``animate`` (figures).
"""

from sphjax import _lazy

__getattr__ = _lazy(__name__)
