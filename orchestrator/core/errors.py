"""Exceptions of the co-simulation core: one small hierarchy, every message names what is at fault."""
from __future__ import annotations


class CosimError(Exception):
    """Base class of every error the orchestrator raises on purpose.

    Attributes
    ----------
    exit_status : int
        The command line's exit status for it, one rule: 1, the work started and failed (a
        run, a check, a calibration experiment); 2 (set by the errors of bad input), the
        command did not start its work because of what the user gave it (an option, a file
        and the FMUs it names, an output folder, a scheduler it cannot reach). An error that
        is not a CosimError is a bug: the command line exits 3.
    """

    exit_status = 1


class InterfaceError(CosimError):
    """FMUs do not fit their roles or connections.

    Attributes
    ----------
    problems : list of str
        Every mismatch found, not only the first.
    """

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


class FmuError(CosimError):
    """An FMI call failed.

    Attributes
    ----------
    instance : str
        Instance name of the FMU.
    call : str
        FMI function that failed.
    time : float or None
        Simulation time of the failure [s].
    messages : list of str
        What the FMU logged with a warning or worse status during the call.
    """

    def __init__(self, instance, call, time, detail, messages=()):
        self.instance, self.call, self.time = instance, call, time
        self.messages = list(messages)
        where = f" at t = {time:.6g} s" if time is not None else ""
        # The message carries the FMU's own error lines; warnings stay in ``messages``.
        errors = [" ".join(m.split()) for m in self.messages
                  if m.startswith(("[ERROR]", "[FATAL]", "[DISCARD]"))]
        logged = f": {' | '.join(errors[-3:])}" if errors else ""
        super().__init__(f"FMU instance '{instance}': {call} failed{where} ({detail}){logged}")


class ObserverError(CosimError):
    """An observer (a recorder, a progress display) failed: the run fails with it, since what
    it was to keep is not kept."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, where a command turns it into one) stopped the work.

    A :class:`KeyboardInterrupt`, so that it stops every caller as Ctrl-C does; its message says
    where it stopped and what was kept.

    Attributes
    ----------
    outcome : object or None
        For a co-simulation: its :class:`~orchestrator.core.execution.Outcome` (status
        ``"interrupted"``, the steps reached).
    """

    outcome = None
