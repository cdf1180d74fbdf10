"""The status values of the FMI calls: fmi2Status (FMI 2.0 §2.1.3, ``fmi2FunctionTypes.h``) and
fmi3Status (FMI 3.0 §2.2.3, ``fmi3FunctionTypes.h``), the one table of their names and values
for the core and the compliance checker alike.

Both enumerations share their values: OK 0, Warning 1, Discard 2, Error 3, Fatal 4; only
fmi2Status has Pending (5).
"""
from __future__ import annotations

#: fmi2Status names by value.
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
#: fmi3Status names by value (FMI 3.0 has no Pending).
FMI3_STATUS_NAMES = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(len(STATUS_NAMES))
#: The statuses with which a call did what it was asked (a warning is still a success).
SUCCEEDED = (OK, WARNING)


def status_name(status, fmi: int = 2) -> str:
    """``fmi2Error`` for 3 (``fmi3Error`` with ``fmi=3``); ``status 7`` for a value that is no
    status of that standard."""
    names = FMI3_STATUS_NAMES if fmi == 3 else STATUS_NAMES
    if isinstance(status, int) and 0 <= status < len(names):
        return names[status]
    return f"status {status!r}"


def status_label(status) -> str | None:
    """The level a status gives a log message: OK, WARNING, DISCARD, ERROR, FATAL or PENDING;
    None for a value that is no fmi2Status."""
    if isinstance(status, int) and 0 <= status < len(STATUS_NAMES):
        return STATUS_NAMES[status][len("fmi2"):].upper()
    return None


def failed(status) -> bool:
    """True for a status worse than a warning (discard, error, fatal, or no status at all)."""
    return status not in SUCCEEDED
