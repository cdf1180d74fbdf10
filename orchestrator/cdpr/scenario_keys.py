"""The one table from scenario keys to FMU variables.

Every key of a scenario file that sets an FMU variable is here once: its table and key, the
FMU role(s) it sets, the variable's FMI name, whether it has one element per cable (``Kp[1]``
.. ``Kp[N]``, N from the FMUs' robot) and its unit. What sets the parameters
(:mod:`.scenario`), what a scenario's ``[parameters]`` and a study's ``[[vary]]`` may not set
(:func:`reserved_variables`), the units of a study's gain axes (:mod:`.study.plan`) and the
table of docs/scenarios.md all derive from it.
"""
from __future__ import annotations

from typing import NamedTuple

__all__ = ["INITIAL_ESTIMATES", "KeyVariable", "ROBOT_ROLES", "SCENARIO_KEYS",
           "InitialEstimate", "key_variable", "keys_of", "markdown_table", "reserved_variables"]


class KeyVariable(NamedTuple):
    """A scenario key and the FMU variable(s) it sets.

    Attributes
    ----------
    table : str
        The scenario table (``controller``).
    key : str
        The key in it (``kp``); "" for the table itself (its presence sets the variable).
    roles : tuple of str
        The FMU roles whose variable of that name it sets (``("pid", "reference")``).
    variable : str
        The FMI name (``Kp``); per cable, the name without its index.
    per_cable : bool
        One element per cable: ``Kp[1]`` .. ``Kp[N]``.
    unit : str
        The variable's unit ("" for an Enumeration or a Boolean, "1" for a pure number).
    reserved : bool
        Only this key may set the variable: a scenario's ``[parameters.<role>]`` and a study's
        ``[[vary]]`` may not.
    """

    table: str
    key: str
    roles: tuple
    variable: str
    per_cable: bool = False
    unit: str = ""
    reserved: bool = True

    @property
    def where(self) -> str:
        """The key as the problem messages name it: ``[controller] kp``."""
        if not self.key:
            return f"the presence of an [{self.table}] table"
        return f"[{self.table}] {self.key}"

    def names(self, n_cables: int) -> list[str]:
        """The FMI names it sets for a robot of ``n_cables`` cables."""
        if not self.per_cable:
            return [self.variable]
        return [f"{self.variable}[{i}]" for i in range(1, n_cables + 1)]


_GAINS = ("pid", "reference")  # the PID and the reference FMU's copy of it (its predictor)
_ESTIMATOR = ("estimator",)

#: Every scenario key that sets an FMU variable, table by table.
SCENARIO_KEYS = (
    KeyVariable("controller", "reference_model", ("reference",), "model"),
    KeyVariable("controller", "kp", _GAINS, "Kp", True, "N.m/rad"),
    KeyVariable("controller", "ki", _GAINS, "Ki", True, "N.m/(rad.s)"),
    KeyVariable("controller", "kd", _GAINS, "Kd", True, "N.m.s/rad"),
    KeyVariable("controller", "winch_feedforward", ("reference",), "winch_feedforward"),
    KeyVariable("estimator", "", ("reference",), "use_estimates"),
    KeyVariable("estimator", "forgetting", _ESTIMATOR, "forgetting", unit="1", reserved=False),
    KeyVariable("estimator", "filter_time", _ESTIMATOR, "filter_time", unit="s", reserved=False),
    KeyVariable("estimator", "update_period", _ESTIMATOR, "update_period", unit="s",
                reserved=False),
    KeyVariable("estimator", "mass_prior_rsd", _ESTIMATOR, "mass_prior_rsd", unit="1",
                reserved=False),
    KeyVariable("estimator", "winch_prior_rsd", _ESTIMATOR, "winch_prior_rsd", unit="1",
                reserved=False),
    KeyVariable("estimator", "torque_noise", _ESTIMATOR, "torque_noise", unit="N.m",
                reserved=False),
    KeyVariable("estimator", "rsd_max", _ESTIMATOR, "rsd_max", unit="1", reserved=False),
    KeyVariable("estimator", "bound_low", _ESTIMATOR, "bound_low", unit="1", reserved=False),
    KeyVariable("estimator", "bound_high", _ESTIMATOR, "bound_high", unit="1", reserved=False),
    KeyVariable("estimator", "weigh", _ESTIMATOR, "weigh", reserved=False),
    KeyVariable("estimator", "bumpless_transfer", ("pid",), "bumpless_transfer", reserved=False),
    KeyVariable("sensing", "encoder_counts", ("plant",), "encoder_counts"),
    KeyVariable("sensing", "q_noise", ("plant",), "q_noise", unit="rad"),
    KeyVariable("sensing", "qd_noise", ("plant",), "qd_noise", unit="rad/s"),
    KeyVariable("sensing", "seed", ("plant",), "noise_seed"),
)

#: ``[robot]``: every key but ``file`` sets the variable of that name of these roles' FMUs
#: (those that have it and do not take it from an initialization coupling).
ROBOT_ROLES = ("reference", "plant")


class InitialEstimate(NamedTuple):
    """With an ``[estimator]`` table, the estimator's initial estimate ``estimate`` is the
    reference's model value ``model`` (per cable: element by element)."""

    estimate: str
    model: str
    per_cable: bool

    def pairs(self, n_cables: int) -> list[tuple[str, str]]:
        """(estimator name, reference name) of each element, for ``n_cables`` cables."""
        if not self.per_cable:
            return [(self.estimate, self.model)]
        return [(f"{self.estimate}[{i}]", f"{self.model}[{i}]") for i in range(1, n_cables + 1)]


#: The estimator's initial estimates, from the reference's model.
INITIAL_ESTIMATES = (InitialEstimate("m_init", "m", False), InitialEstimate("J_init", "J", True),
                     InitialEstimate("f_v_init", "f_v", True), InitialEstimate("r", "r", True))

_BY_KEY = {(k.table, k.key): k for k in SCENARIO_KEYS}


def key_variable(table: str, key: str) -> KeyVariable:
    """The entry of ``[table] key`` (KeyError if the key sets no FMU variable)."""
    return _BY_KEY[(table, key)]


def keys_of(table: str) -> dict[str, KeyVariable]:
    """Key -> entry, of the keys of ``table`` that set an FMU variable (not the table's
    presence)."""
    return {k.key: k for k in SCENARIO_KEYS if k.table == table and k.key}


def reserved_variables(n_cables: int) -> dict[tuple[str, str], str]:
    """(role, FMI name) -> why a scenario's ``[parameters]`` (or a study's ``[[vary]]``) may
    not set it, for the scenario keys of a robot of ``n_cables`` cables."""
    out = {}
    for k in SCENARIO_KEYS:
        if not k.reserved:
            continue
        # the per-cable keys of a table that set the same roles are named together
        same = [o.key for o in SCENARIO_KEYS if k.per_cable and o.per_cable and o.reserved
                and (o.table, o.roles) == (k.table, k.roles)]
        why = f"is set by [{k.table}] {', '.join(same)}" if same else f"is set by {k.where}"
        for role in k.roles:
            for name in k.names(n_cables):
                out[(role, name)] = why
    return out


def markdown_table() -> str:
    """The table as docs/scenarios.md shows it."""
    rows = ["| Scenario key | FMU variable(s) | Per cable | Unit |", "|---|---|---|---|"]
    for k in SCENARIO_KEYS:
        names = ", ".join(f"`{r}.{k.variable}{'[i]' if k.per_cable else ''}`" for r in k.roles)
        key = f"`[{k.table}] {k.key}`" if k.key else f"an `[{k.table}]` table"
        rows.append(f"| {key} | {names} | {'yes' if k.per_cable else 'no'} | {k.unit or '-'} |")
    return "\n".join(rows)

