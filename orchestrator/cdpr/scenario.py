"""A scenario against its FMUs: the value of every parameter to set, the variables to record.

The file format and its checks are in :mod:`.schema`; here the scenario meets the FMUs'
model descriptions (fmpy ``ScalarVariable`` by name), and every name and value it sets is
checked against them. The reference model is chosen by the name of an item of the
reference FMU's Enumeration ``model``, read from its model description.
"""
from __future__ import annotations

from .roles import cable_count, connections, init_couplings
from .scenario_keys import INITIAL_ESTIMATES, ROBOT_ROLES, key_variable, reserved_variables
from .schema import GAIN_KEYS, Problems, Scenario

__all__ = ["DEFAULT_RECORD", "OPTIONAL_RECORD", "Scenario", "cable_count", "check_reference_model",
           "enumeration_items", "fmu_parameters", "recorded_variables", "reserved",
           "scenario_parameters", "scenario_record"]

def _cables(n):
    return range(1, n + 1)


def default_record(n: int = 3) -> tuple:
    """Variables always recorded for a robot of ``n`` cables: what the paper's figures need
    (all part of the role interfaces)."""
    return tuple(
        [("reference", f"x_rg[{i}]") for i in (1, 2, 3)] + [("plant", f"x[{i}]") for i in (1, 2, 3)]
        + [("reference", f"q_ref[{i}]") for i in _cables(n)] + [("plant", f"q[{i}]") for i in _cables(n)]
        + [("pid", f"zeta_m[{i}]") for i in _cables(n)] + [("plant", f"zeta[{i}]") for i in _cables(n)]
    )


def optional_record(n: int = 3) -> tuple:
    """Recorded as well when the FMU has them (ours do; a replacement FMU need not)."""
    return tuple(
        [("plant", f"tau[{i}]") for i in _cables(n)] + [("reference", f"x_model[{i}]") for i in (1, 2, 3)]
        + [("estimator", "m_hat"), ("estimator", "m_rsd")]
        + [("estimator", f"{name}[{i}]") for name in ("J_hat", "f_v_hat") for i in _cables(n)]
    )


#: The paper robot's (3 cables).
DEFAULT_RECORD, OPTIONAL_RECORD = default_record(3), optional_record(3)
#: The reference FMU's parameter that selects the reference model (an Enumeration).
_MODEL_KEY = key_variable("controller", "reference_model")
MODEL_VARIABLE = (_MODEL_KEY.roles[0], _MODEL_KEY.variable)


def reserved(n_cables: int) -> dict:
    """(instance, variable) -> why a scenario's [parameters] (or a study's [[vary]]) may not
    set it, for FMUs of a robot of ``n_cables`` cables: the inputs the system sets, and the
    variables of the scenario keys (:func:`.scenario_keys.reserved_variables`)."""
    out = {}
    for c in init_couplings(n_cables):
        out[(c.target, c.target_var)] = (f"is set at initialization from {c.source}."
                                         f"{c.source_var}, so that the run starts at rest")
    for c in connections(n_cables):
        out[(c.target, c.target_var)] = f"is a connected input, set from {c.source}.{c.source_var}"
    out.update(reserved_variables(n_cables))
    return out


def enumeration_items(var) -> dict[str, int]:
    """Item name -> value of an Enumeration variable (fmpy ``ScalarVariable``); empty for
    a variable of another type."""
    if var is None or var.type != "Enumeration" or var.declaredType is None:
        return {}
    return {item.name: int(item.value) for item in var.declaredType.items}


def _reference_model(scenario: Scenario, variables_of: dict, problems: Problems):
    """The value of the reference FMU's ``model`` for the scenario's reference model name."""
    inst, name = MODEL_VARIABLE
    if inst not in variables_of:  # its FMU is missing: noted where it is looked for
        return None
    var = variables_of[inst].get(name)
    where, model = "[controller] reference_model", scenario.controller.reference_model
    items = enumeration_items(var)
    if var is None:
        problems.add(where, f"FMU instance '{inst}' has no variable '{name}' (the Enumeration "
                     "of the reference models)")
    elif not items:
        problems.add(where, f"'{inst}.{name}' is {var.type}; the reference model is chosen by "
                     "name, so it must be an Enumeration whose items name the models")
    elif model not in items:
        problems.add(where, f"'{model}' is not an item of the Enumeration "
                     f"'{var.declaredType.name}' of '{inst}.{name}'; allowed values: "
                     f"{', '.join(items)}")
    return items.get(model)


def check_reference_model(scenario: Scenario, variables_of: dict,
                          problems: Problems | None = None) -> None:
    """Raise :class:`~.schema.ScenarioError` if the scenario's reference model is not an item
    of the reference FMU's Enumeration (what :func:`fmu_parameters` also checks); with
    ``problems``, note it there instead."""
    own = Problems(scenario.source) if problems is None else problems
    _reference_model(scenario, variables_of, own)
    if problems is None:
        own.raise_if_any()


def _controller_values(scenario: Scenario, variables_of: dict, out: dict, problems: Problems):
    c = scenario.controller
    model = _reference_model(scenario, variables_of, problems)
    if model is not None:
        out[MODEL_VARIABLE[0]][MODEL_VARIABLE[1]] = model
    if c.winch_feedforward:  # false is the FMU's default; a replacement need not have it then
        entry = key_variable("controller", "winch_feedforward")
        out[entry.roles[0]][entry.variable] = True
    # The gains go to the PID and to the reference FMU's copy of it (its predictor). A
    # replacement FMU without gain parameters is fine unless the scenario set gains itself.
    n = cable_count(variables_of)
    for key in GAIN_KEYS:
        gains = getattr(c, key)
        if key not in c.per_winch:
            gains = gains[:1] * n
        elif len(gains) != n:
            problems.add(f"[controller] {key}", f"a list of {len(gains)} gains; the FMUs' robot "
                         f"has N = {n} cables: give {n} gains (one per winch) or one number")
            continue
        entry = key_variable("controller", key)
        for name, g in zip(entry.names(n), gains):
            for inst in entry.roles:
                if name in variables_of.get(inst, {}) or (inst == "pid" and c.gains_given):
                    out[inst][name] = g


def _robot_values(scenario: Scenario, variables_of: dict, out: dict, problems: Problems):
    """[robot] goes to the reference and the plant (:data:`.scenario_keys.ROBOT_ROLES`),
    wherever the FMU has the parameter."""
    coupled = {(c.target, c.target_var) for c in init_couplings(cable_count(variables_of))}
    for name, value in scenario.robot.items():
        hits = [inst for inst in ROBOT_ROLES
                if name in variables_of.get(inst, {}) and (inst, name) not in coupled]
        for inst in hits:
            out[inst][name] = value
        if not hits and set(ROBOT_ROLES) <= set(variables_of):
            problems.add(f"[robot] {name}", "no FMU has a parameter of this name; the robot "
                         "table sets parameters of the reference and plant FMUs")


def _model_values(scenario: Scenario, out: dict, problems: Problems):
    """[model] parameters go to the reference FMU, in place of [robot]'s values there."""
    for name in scenario.model_parameters:
        if name in scenario.parameters.get("reference", {}):
            problems.add(f"[parameters.reference] {name}", "is set by the [model] parameters "
                         "file too; set it in one place")
    out["reference"].update(scenario.model_parameters)


def _start(variables: dict, name: str):
    var = variables.get(name)
    return None if var is None or var.start is None else float(var.start)


def _estimator_values(scenario: Scenario, variables_of: dict, out: dict):
    """[estimator] to the estimator, whose initial estimates are the reference's model, and
    use_estimates to the reference; [sensing] to the plant."""
    for inst, values in scenario.sensing.fmu_values().items():
        out[inst].update(values)
    if scenario.estimator is None:
        return
    presence = key_variable("estimator", "")
    out[presence.roles[0]][presence.variable] = True
    pairs = [p for e in INITIAL_ESTIMATES for p in e.pairs(cable_count(variables_of))]
    for est_name, ref_name in pairs:
        value = out["reference"].get(ref_name, _start(variables_of.get("reference", {}), ref_name))
        if value is not None and est_name in variables_of.get("estimator", {}):
            out["estimator"][est_name] = value
    for key, value in scenario.estimator.settings.items():  # to the FMU the key table names
        entry = key_variable("estimator", key)
        out[entry.roles[0]][entry.variable] = value


def _parameter_values(scenario: Scenario, variables_of: dict, out: dict, problems: Problems):
    taken = reserved(cable_count(variables_of))
    for inst, table in scenario.parameters.items():
        for name in table:
            if (inst, name) in taken:
                problems.add(f"[parameters.{inst}] {name}", taken[(inst, name)])
        out[inst].update(table)


def _type_problem(var, value) -> str | None:
    wrong = {"Real": isinstance(value, bool) or not isinstance(value, (int, float)),
             "Integer": isinstance(value, bool) or not isinstance(value, int),
             "Boolean": not isinstance(value, bool)}
    kind = "Integer" if var.type == "Enumeration" else var.type
    if wrong.get(kind, False):
        return f"is {kind}; got {type(value).__name__} {value!r}"
    unit = getattr(var, "unit", "") or ""
    low, high = getattr(var, "min", None), getattr(var, "max", None)
    if var.type in ("Real", "Integer") and low is not None and value < float(low):
        return f"{value!r} is below its minimum {low} {unit}"
    if var.type in ("Real", "Integer") and high is not None and value > float(high):
        return f"{value!r} is above its maximum {high} {unit}"
    return None


def _setting_problem(variables: dict, inst: str, name: str, value) -> str | None:
    """Why ``inst.name = value`` cannot be set, or None."""
    var = variables.get(name)
    if var is None:
        close = sorted(n for n in variables if n.split("[")[0] == name.split("[")[0])[:6]
        hint = f"; did you mean one of {', '.join(close)}?" if close else ""
        return f"FMU instance '{inst}' has no variable '{name}'{hint}"
    if var.causality not in ("parameter", "input"):
        return f"has causality '{var.causality}'; only parameters and inputs can be set"
    return _type_problem(var, value)


def fmu_parameters(scenario: Scenario, variables_of: dict) -> dict:
    """Resolve the scenario into {instance: {FMI variable: value}}, checking every name.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    variables_of : dict
        Instance name -> {variable name: fmpy ScalarVariable}.

    Raises
    ------
    ScenarioError
        With every variable the FMU does not have or that cannot be set, every value of the
        wrong type or out of range, and a reference model that is not an item of the
        reference FMU's Enumeration.
    """
    problems = Problems(scenario.source)
    out = scenario_parameters(scenario, variables_of, problems)
    problems.raise_if_any()
    return out


def scenario_parameters(scenario: Scenario, variables_of: dict, problems: Problems) -> dict:
    """:func:`fmu_parameters`, every problem noted in ``problems``; the parameters of an
    instance missing from ``variables_of`` (its FMU could not be read) are not checked."""
    out = {inst: {} for inst in scenario.roles}
    _controller_values(scenario, variables_of, out, problems)
    _robot_values(scenario, variables_of, out, problems)
    _model_values(scenario, out, problems)
    _estimator_values(scenario, variables_of, out)
    _parameter_values(scenario, variables_of, out, problems)
    for inst, table in out.items():
        for name, value in table.items():
            if inst not in variables_of:
                continue
            problem = _setting_problem(variables_of[inst], inst, name, value)
            if problem is not None:
                problems.add(_parameter_key(scenario, inst, name), problem)
    return out


def _parameter_key(scenario: Scenario, inst: str, name: str) -> str:
    """The table and key that set ``inst.name``."""
    if name in scenario.parameters.get(inst, {}):
        return f"[parameters.{inst}] {name}"
    if inst == "estimator" and scenario.estimator is not None and name in scenario.estimator.settings:
        return f"[estimator] {name}"
    if name in scenario.robot and inst in ROBOT_ROLES:
        return f"[robot] {name}"
    return f"parameter '{inst}.{name}'"


def recorded_variables(scenario: Scenario, variables_of: dict) -> list[tuple[str, str]]:
    """Default, optional (when present) and scenario-chosen variables to record.

    Raises
    ------
    ScenarioError
        For every variable the scenario asks for that does not exist or is not Real.
    """
    problems = Problems(scenario.source)
    out = scenario_record(scenario, variables_of, problems)
    problems.raise_if_any()
    return out


def scenario_record(scenario: Scenario, variables_of: dict, problems: Problems) -> list:
    """:func:`recorded_variables`, every problem noted in ``problems``; a variable of an
    instance missing from ``variables_of`` (its FMU could not be read) is not checked."""
    cables = cable_count(variables_of)
    out = list(default_record(cables))
    out += [(i, n) for i, n in optional_record(cables) if n in variables_of.get(i, {})]
    for inst, name in scenario.simulation.record:
        if inst not in variables_of:
            continue
        var = variables_of[inst].get(name)
        if var is None:
            problems.add("[simulation] record", f"FMU instance '{inst}' has no variable '{name}'")
        elif var.type != "Real":
            problems.add("[simulation] record",
                         f"'{inst}.{name}' is {var.type}; only Real variables can be recorded")
        elif (inst, name) not in out:
            out.append((inst, name))
    return out
