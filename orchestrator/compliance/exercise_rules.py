"""What the dynamic checks (``check --exercise``) report: the checks, and the rules they apply.

A *check* is a procedure run in a process of its own (``exercise.reset``); a *rule* is what a
finding of a check rests on (``exercise.reset-restores``), with a severity as the static rules
have (:mod:`.findings`): an **error** where FMI 2.0 is violated (a crash or a hang, a state
or a reset that does not restore, a status the call may not return, fmi2OK where an error is
due), a **warning** where the standard allows what was seen and only robustness or
interoperability is at stake (foreign bytes accepted as a state, a non-finite value passed
through silently, memory growth). This module is the one owner of both: the worker names the
rule of each finding, :mod:`.exercise` gives it its severity and source from here, and the
tables of checks and rules in docs/compliance.md are written from these entries
(:mod:`.rule_tables`).
"""
from __future__ import annotations

from typing import NamedTuple

from .findings import ERROR, WARNING, Rule


class Check(NamedTuple):
    """A dynamic check.

    Attributes
    ----------
    id : str
        ``exercise.<name>``; ``<name>`` is what ``--checks`` accepts.
    summary : str
        What the check does to the FMU.
    rules : tuple of str
        Ids of the rules its findings rest on, besides :data:`EVERY_CHECK`.
    """

    id: str
    summary: str
    rules: tuple[str, ...]


_STATE = "robustness, beyond FMI 2.0 §2.1.8"
_NON_FINITE = "robustness, beyond FMI 2.0 §2.1.3"

#: rule id -> rule: its severity, the source it rests on, what it requires.
RULES = {r.id: r for r in (
    Rule("exercise.load", ERROR, "FMI 2.0 §2.3, §4; FMI 3.0 §2.5, §4",
         "the FMU has a co-simulation interface and its binary for this platform loads"),
    Rule("exercise.crash", ERROR, "FMI 2.0 §2.1.3",
         "no FMI call ends the process (a signal or an exit): FMI 2.0 reports a run-time "
         "exception such as an access violation as fmi2Fatal"),
    Rule("exercise.hang", ERROR, "FMI 2.0 §2.1.3",
         "every FMI call returns its status within --timeout seconds"),
    Rule("exercise.allowed-status", ERROR, "FMI 2.0 §2.1.3",
         "a call returns a status its function may return: fmi2Discard only from "
         "fmi2SetReal/Integer/Boolean/String and fmi2DoStep, fmi2Pending only from fmi2DoStep"),
    Rule("exercise.legal-call", ERROR, "FMI 2.0 §2.1.3, §4.2.4",
         "a call the co-simulation state machine allows, with valid arguments, returns fmi2OK "
         "or fmi2Warning (fmi2Instantiate an instance, not NULL; fmi2DoStep in the random "
         "sequences may also return fmi2Discard)"),
    Rule("exercise.default-step", WARNING, "interoperability, beyond FMI 2.0 §4.2.2",
         "fmi2DoStep with the default start values does not return fmi2Discard (if it does, "
         "the check cannot go on)"),
    Rule("exercise.independent-instances", ERROR, "FMI 2.0 §2.1.5, §4.3.1",
         "instances are independent: a second life cycle in the same process, and each of two "
         "instances stepped alternately, give the outputs of one instance alone, bit for bit"),
    Rule("exercise.reset-restores", ERROR, "FMI 2.0 §2.1.6",
         "after fmi2Reset the instance is as after fmi2Instantiate: a life cycle gives the "
         "outputs of the first one, or of a fresh instance, bit for bit"),
    Rule("exercise.state-restores", ERROR, "FMI 2.0 §2.1.8",
         "fmi2SetFMUstate of a state from fmi2GetFMUstate, or from fmi2DeSerializeFMUstate of "
         "the bytes of fmi2SerializeFMUstate (in the same or a fresh instance), repeats the "
         "outputs that followed it, bit for bit"),
    Rule("exercise.state-memory", WARNING, _STATE,
         "resident memory grows by at most 16 MiB over 200 fmi2GetFMUstate/fmi2FreeFMUstate "
         "cycles (a master saving a state every step would run out of memory)"),
    Rule("exercise.invalid-vr", ERROR, "FMI 2.0 §2.1.7",
         "fmi2Get/fmi2Set with an unknown value reference, or one of another base type, "
         "returns fmi2Error; the instance can still be freed"),
    Rule("exercise.illegal-call", ERROR, "FMI 2.0 §4.2.4",
         "a call the co-simulation state machine forbids returns fmi2Error (not fmi2OK, not "
         "fmi2Fatal)"),
    Rule("exercise.non-finite-output", WARNING, _NON_FINITE,
         "a NaN or infinite Real input that makes an output non-finite is flagged: fmi2Warning, "
         "fmi2Discard or fmi2Error from the set or the step, not fmi2OK from both"),
    Rule("exercise.non-finite-fatal", WARNING, _NON_FINITE,
         "a NaN or infinite Real input gives no fmi2Fatal, which ends every instance of the "
         "FMU (fmi2Error or fmi2Discard suffices)"),
    Rule("exercise.state-bytes-length", WARNING, _STATE,
         "fmi2DeSerializeFMUstate of bytes of another length than a serialized state "
         "(truncated, one byte, seven random bytes) returns fmi2Error"),
    Rule("exercise.undeclared-dependency", ERROR, "FMI 2.0 §2.2.8",
         "a known that ModelStructure does not list for an initial unknown (in initialization "
         "mode) or an output (at a communication point), set to another value alone, leaves "
         "that unknown unchanged, bit for bit"),
    Rule("exercise.dependency-unchecked", WARNING, "interoperability, beyond FMI 2.0 §2.2.8",
         "every known left out of a dependency list can be set to another value (0.1 % off "
         "its start value, either way), so that the list can be checked"),
    Rule("exercise.state-bytes-decoded", WARNING, _STATE,
         "fmi2DeSerializeFMUstate of bytes in the FMU's own frame (its payload's length and "
         "its checksum rebuilt) around a payload it cannot use (b\"garbage!\", zeros, half "
         "the payload) returns fmi2Error at once, not a state that fmi2SetFMUstate or the next "
         "fmi2DoStep refuses"),
    Rule("exercise.set-state-truthful", ERROR, "FMI 2.0 §2.1.3, §2.1.8",
         "fmi2SetFMUstate of a state that fmi2DeSerializeFMUstate accepted returns fmi2OK only "
         "when it restored it: not while it logs a message of status fmi2Error or worse"),
    Rule("exercise.setup-finite", WARNING, "robustness, beyond FMI 2.0 §2.1.6",
         "fmi2SetupExperiment with a NaN tolerance (toleranceDefined), a NaN startTime or a "
         "NaN stopTime (stopTimeDefined) returns fmi2Error: fmi2OK would let the run go on "
         "with no tolerance or no time"),
    Rule("exercise.fmi3-legal-call", ERROR, "FMI 3.0 §2.2.3, §4.2",
         "FMI 3.0: a call the co-simulation state machine allows, with valid arguments, returns "
         "fmi3OK or fmi3Warning (fmi3InstantiateCoSimulation an instance, not NULL)"),
    Rule("exercise.fmi3-independent-instances", ERROR, "FMI 3.0 §2.3.1",
         "FMI 3.0: a second life cycle in the same process gives the outputs of the first, "
         "bit for bit"),
    Rule("exercise.fmi3-reset-restores", ERROR, "FMI 3.0 §2.3.6",
         "FMI 3.0: after fmi3Reset the instance is as after instantiation: a life cycle gives "
         "the outputs of the first one, bit for bit"),
    Rule("exercise.fmi3-state-restores", ERROR, "FMI 3.0 §2.3.8",
         "FMI 3.0: fmi3SetFMUState of a state from fmi3GetFMUState, or from "
         "fmi3DeserializeFMUState of fmi3SerializeFMUState's bytes (in the same or a fresh "
         "instance), repeats the outputs that followed it, bit for bit"),
    Rule("exercise.state-bytes-content", WARNING, _STATE,
         "fmi2DeSerializeFMUstate of random bytes of a serialized state's length returns "
         "fmi2Error (FMI 2.0 gives no means to recognise them; a magic number or a checksum "
         "does)"),
)}

#: The rules every check applies: whatever it does, these may be found in it.
EVERY_CHECK = ("exercise.crash", "exercise.hang", "exercise.allowed-status",
               "exercise.legal-call", "exercise.default-step")

#: check id -> check, in the order they run.
CHECKS = {c.id: c for c in (
    Check("exercise.life-cycle",
          "instantiate, fmi2SetupExperiment, enter and exit initialization with the default "
          "start values, a few fmi2DoStep (DefaultExperiment step size, else 1 ms), terminate, "
          "free; twice in one process",
          ("exercise.independent-instances",)),
    Check("exercise.reset",
          "run N steps, fmi2Reset, initialize again, run N steps",
          ("exercise.reset-restores",)),
    Check("exercise.state",
          "with canGetAndSetFMUstate: run, fmi2GetFMUstate, run M steps, fmi2SetFMUstate, run "
          "M steps again; then 200 get/free cycles, measuring the resident memory",
          ("exercise.state-restores", "exercise.state-memory")),
    Check("exercise.serialize",
          "with canSerializeFMUstate: the same through fmi2SerializeFMUstate and "
          "fmi2DeSerializeFMUstate, into the same and into a fresh instance",
          ("exercise.state-restores",)),
    Check("exercise.interleaved",
          "two instances stepped alternately against one alone (skipped with "
          "canBeInstantiatedOnlyOncePerProcess)",
          ("exercise.independent-instances",)),
    Check("exercise.non-finite",
          "NaN, +inf, -inf into each Real input, one at a time in a fresh instance, then a step",
          ("exercise.non-finite-output", "exercise.non-finite-fatal")),
    Check("exercise.value-references",
          "fmi2Get/Set of Real, Integer, Boolean and String with value references 99999, "
          "2^32-1 and one of another type, each in a fresh instance, then fmi2FreeInstance",
          ("exercise.invalid-vr",)),
    Check("exercise.call-order",
          "fmi2DoStep before initialization, fmi2DoStep and fmi2SetReal of an input after "
          "fmi2Terminate, fmi2SetupExperiment after initialization, "
          "fmi2EnterInitializationMode twice, fmi2ExitInitializationMode without enter, "
          "fmi2Terminate twice; each followed by fmi2Reset and a normal life cycle",
          ("exercise.illegal-call", "exercise.reset-restores")),
    Check("exercise.corrupt-state",
          "with canSerializeFMUstate: fmi2DeSerializeFMUstate of a valid state's bytes "
          "truncated to half and by one byte, of b\"\\0\", of seeded random bytes of the valid "
          "length (at least 16) and of 7 seeded random bytes, then fmi2FreeInstance; and, where "
          "the valid bytes end in a checksum (FNV-1a, CRC-32, Adler-32) with the payload's "
          "length before the payload, that frame rebuilt around b\"garbage!\", zeros and half "
          "the payload, each accepted one set with fmi2SetFMUstate and stepped",
          ("exercise.state-bytes-length", "exercise.state-bytes-content",
           "exercise.state-bytes-decoded", "exercise.set-state-truthful")),
    Check("exercise.setup-arguments",
          "fmi2SetupExperiment with a NaN tolerance (toleranceDefined), a NaN startTime and a "
          "NaN stopTime (stopTimeDefined), each in a fresh instance, then fmi2FreeInstance",
          ("exercise.setup-finite",)),
    Check("exercise.dependencies",
          "for each dependency list of ModelStructure (InitialUnknowns, Outputs), each known it "
          "leaves out set alone to its start value ±0.1 % in a fresh instance: the initial "
          "unknowns read in initialization mode, the outputs after it, before any step",
          ("exercise.undeclared-dependency", "exercise.dependency-unchecked")),
    Check("exercise.random",
          "--sequences seeded random sequences of 30 legal calls: fmi2SetReal of inputs (start "
          "value ±10 %, within min/max), gets, fmi2DoStep of varying positive sizes (if "
          "canHandleVariableCommunicationStepSize), get/set/free FMU state, reset, terminate "
          "and reset",
          ()),
)}

#: check name -> the rules its findings rest on for an FMI 3.0 FMU (:mod:`.exercise_fmi3`);
#: the checks not named here are reported as "not exercised for FMI 3.0".
FMI3_CHECKS = {"life-cycle": ("exercise.fmi3-legal-call", "exercise.fmi3-independent-instances"),
               "reset": ("exercise.fmi3-legal-call", "exercise.fmi3-reset-restores"),
               "state": ("exercise.fmi3-legal-call", "exercise.fmi3-state-restores"),
               "serialize": ("exercise.fmi3-legal-call", "exercise.fmi3-state-restores")}

#: The pseudo-check reported when the FMU cannot be run at all.
LOAD = RULES["exercise.load"]
#: Short names accepted by ``--checks``.
NAMES = [c.split(".", 1)[1] for c in CHECKS]


def rules_of(check: str) -> tuple[str, ...]:
    """Ids of every rule a finding of ``check`` (a check id) may rest on."""
    return CHECKS[check].rules + EVERY_CHECK
