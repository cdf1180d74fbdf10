"""The dynamic checks of ``cdpr-cosim check --exercise``, grouped by topic; importing this
package registers every one of them in :mod:`..exercise_rules` (in this order, the order they
run): the life cycle, the FMU state, values, the call order, dependencies, random sequences.
"""
from __future__ import annotations

from . import life_cycle, state, values, call_order, dependencies, random_sequences  # noqa: F401
from ..exercise_rules import CHECKS, EVERY_CHECK, LOAD, RULES, find, names, rules_of  # noqa: F401

#: Short names accepted by ``--checks``.
NAMES = names()
