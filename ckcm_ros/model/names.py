"""Names shared by the model, the nodes, the recorder, the analyzer and the tests.

>>> FORCE_TERMS
('inertial', 'velocity', 'gravity', 'total')
>>> ACTUATOR_NAMES[0], len(ACTUATOR_NAMES)
('act1', 6)
"""

from __future__ import annotations

from .dynamics import ForceSplit

#: The terms of eq (45) in the order of :class:`ForceSplit`: the rows of ``actuator/force_terms``
#: and the columns of the reports.
FORCE_TERMS: tuple[str, ...] = ForceSplit._fields
#: Actuator (joint) names in the paper's order (the attachment points of eqs 1-4).
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"act{i}" for i in range(1, 7))
