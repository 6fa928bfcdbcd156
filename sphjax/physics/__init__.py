"""What is simulated: the fluid, its walls and inlet, and the platelets.

``fluid`` (equation of state and the fused pair pass), ``kernels`` (the smoothing kernels),
``walls`` (dummy particles), ``inflow`` (inlet and outlet), ``drive`` (steady or pulsatile),
``lumen`` (a straight or narrowed channel), ``platelets`` (adhesion and aggregation springs),
``bodies`` (platelets of a fixed size), ``steric`` (their contact), ``agonist`` (released ADP).
"""

from sphjax import _lazy

__getattr__ = _lazy(__name__)
