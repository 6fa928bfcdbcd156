"""Running scenes: one run, batches and studies, and what they write.

``simulation`` (the built scene and its chunked runner), ``runner`` (``simulate``: outputs,
progress, restarts), ``sweep`` (many members of one scene), ``study`` and ``cluster``
(ensembles as tasks on Dask), ``work`` (a run's size and limits before it is built),
``io`` (HDF5 snapshots and run directories), ``owned`` (files written only where owned),
``reads`` (run files read back, checked), ``config`` (scenes as TOML), ``xdmf`` (ParaView).
"""

from sphjax import _lazy

__getattr__ = _lazy(__name__)
