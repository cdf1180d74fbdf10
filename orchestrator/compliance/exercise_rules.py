"""The registry of the dynamic checks (``check --exercise``) and of the rules they apply.

A *check* is a procedure run in a process of its own (``exercise.reset``); a *rule* is what a
finding of a check rests on (``exercise.reset-restores``), with a severity as the static rules
have (:mod:`.findings`): an **error** where the standard is violated (a crash or a hang, a state
or a reset that does not restore, a status the call may not return, OK where an error is
due), a **warning** where the standard allows what was seen and only robustness or
interoperability is at stake (foreign bytes accepted as a state, a non-finite value passed
through silently, memory growth).

A check is a function decorated with :func:`check`, in the module of its topic
(:mod:`.checks`): the decorator carries its name, the FMI versions it applies to, what it does
and the rules of its findings, each declared once with :func:`rule` (as the static ``@rule``
carries a static rule's severity and source). The worker runs the registered function, the
parent gives each finding its severity and source from here, ``--checks`` accepts the names
registered, and the tables of checks and rules in docs/compliance.md are written from these
entries (:mod:`.rule_tables`). Importing :mod:`.checks` fills the registry.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

from .findings import ERROR, WARNING, Rule


class Check(NamedTuple):
    """A dynamic check, for one FMI version.

    Attributes
    ----------
    id : str
        ``exercise.<name>``; ``<name>`` is what ``--checks`` accepts.
    fmi : int
        The FMI major version it applies to (2 or 3).
    summary : str
        What the check does to the FMU.
    rules : tuple of str
        Ids of the rules its findings rest on, besides those of :data:`EVERY_CHECK`.
    run : callable
        ``run(session)``, in the worker's process.
    """

    id: str
    fmi: int
    summary: str
    rules: tuple[str, ...]
    run: Callable


#: rule id -> rule: its severity, the source it rests on, what it requires.
RULES: dict[str, Rule] = {}
#: check id -> FMI version -> check, in the order they were registered (the order they run).
CHECKS: dict[str, dict[int, Check]] = {}


def rule(rule_id: str, severity: str, section: str, summary: str) -> str:
    """Declare the rule ``rule_id`` (once: its one owner) and return its id."""
    if rule_id in RULES:
        raise ValueError(f"{rule_id}: rule declared twice")
    RULES[rule_id] = Rule(rule_id, severity, section, summary)
    return rule_id


def check(name: str, summary: str, *, fmi: tuple[int, ...], rules: tuple[str, ...] = ()):
    """Register the decorated function as the check ``exercise.<name>`` for each version of
    ``fmi``; ``rules``: ids of rules declared with :func:`rule`."""
    unknown = [r for r in rules if r not in RULES]
    if unknown:
        raise KeyError(f"exercise.{name}: {', '.join(unknown)} not declared with rule()")

    def register(fn):
        for version in fmi:
            versions = CHECKS.setdefault(f"exercise.{name}", {})
            if version in versions:
                raise ValueError(f"exercise.{name}: registered twice for FMI {version}.0")
            versions[version] = Check(f"exercise.{name}", version, summary, tuple(rules), fn)
        return fn
    return register


LOAD = rule("exercise.load", ERROR, "FMI 2.0 §2.3, §4; FMI 3.0 §2.5, §4",
            "the FMU has a co-simulation interface and its binary for this platform loads")
CRASH = rule("exercise.crash", ERROR, "FMI 2.0 §2.1.3",
             "no FMI call ends the process (a signal or an exit): FMI 2.0 reports a run-time "
             "exception such as an access violation as fmi2Fatal (FMI 3.0 §2.2.4 as fmi3Fatal)")
HANG = rule("exercise.hang", ERROR, "FMI 2.0 §2.1.3",
            "every FMI call returns its status within --timeout seconds")
ALLOWED_STATUS = rule(
    "exercise.allowed-status", ERROR, "FMI 2.0 §2.1.3",
    "a call returns a status its function may return: fmi2Discard only from "
    "fmi2SetReal/Integer/Boolean/String and fmi2DoStep, fmi2Pending only from fmi2DoStep")
LEGAL_CALL = rule(
    "exercise.legal-call", ERROR, "FMI 2.0 §2.1.3, §4.2.4",
    "a call the co-simulation state machine allows, with valid arguments, returns fmi2OK "
    "or fmi2Warning (fmi2Instantiate an instance, not NULL; fmi2DoStep in the random "
    "sequences may also return fmi2Discard)")
DEFAULT_STEP = rule(
    "exercise.default-step", WARNING, "interoperability, beyond FMI 2.0 §4.2.2",
    "fmi2DoStep with the default start values does not return fmi2Discard (if it does, "
    "the check cannot go on)")
FMI3_ALLOWED_STATUS = rule(
    "exercise.fmi3-allowed-status", ERROR, "FMI 3.0 §2.2.4",
    "FMI 3.0: a call returns an fmi3Status (0 to 4); fmi3Discard only from fmi3Set<type>, "
    "fmi3DoStep and fmi3EnterInitializationMode/fmi3ExitInitializationMode")
FMI3_LEGAL_CALL = rule(
    "exercise.fmi3-legal-call", ERROR, "FMI 3.0 §2.2.4, §2.3, §4.2",
    "FMI 3.0: a call the co-simulation state machine allows, with valid arguments, returns "
    "fmi3OK or fmi3Warning (fmi3InstantiateCoSimulation an instance, not NULL; fmi3DoStep in "
    "the random sequences may also return fmi3Discard)")

#: FMI version -> the rules every check applies: whatever it does, these may be found in it.
EVERY_CHECK = {2: (CRASH, HANG, ALLOWED_STATUS, LEGAL_CALL, DEFAULT_STEP),
               3: (CRASH, HANG, FMI3_ALLOWED_STATUS, FMI3_LEGAL_CALL)}


def names() -> list[str]:
    """The short names ``--checks`` accepts, in the order the checks run."""
    return [c.split(".", 1)[1] for c in CHECKS]


def find(check_id: str, fmi: int) -> Check | None:
    """The check ``check_id`` for FMI ``fmi``, or None when it does not apply to it."""
    return CHECKS.get(check_id, {}).get(fmi)


def rules_of(check_id: str, fmi: int = 2) -> tuple[str, ...]:
    """Ids of every rule a finding of ``check_id`` on an FMI ``fmi`` FMU may rest on."""
    found = find(check_id, fmi)
    return (found.rules if found else ()) + EVERY_CHECK[fmi]
