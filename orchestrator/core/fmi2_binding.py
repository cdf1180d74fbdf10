"""The ctypes binding of FMI 2.0 co-simulation: fmpy's ``FMU2Slave`` and its C types, and the
one way of setting up the callback structure.

The master (:mod:`.slave`) and the compliance checker's worker
(:mod:`orchestrator.compliance.exercise_worker`) both load FMI 2.0 binaries through this module
and nowhere else.
"""
from __future__ import annotations

import logging
from ctypes import byref

from fmpy import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2FMUstate, fmi2Integer, fmi2Real, fmi2String, fmi2ValueReference)

logger = logging.getLogger(__name__)

#: The C types of the binding.
ValueReference, Real, FMUState = fmi2ValueReference, fmi2Real, fmi2FMUstate
#: base type -> (C type, to a Python value) for fmi2Get/Set<type>.
TYPES = {"Real": (fmi2Real, float), "Integer": (fmi2Integer, int),
         "Boolean": (fmi2Boolean, lambda v: int(v)), "String": (fmi2String, lambda v: v)}


def callbacks(log) -> fmi2CallbackFunctions:
    """A callback structure whose logger is ``log(env, instance, status, category, message)``
    (bytes as the FMU passes them), with fmpy's calloc and free.

    fmpy's logger proxy formats the varargs of the messages; it keeps a single Python logger
    for the whole process, so one structure must serve every instance of a process (the caller
    keeps it alive as long as any instance lives, and routes by the instance name).
    """
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:  # the proxy only formats varargs; messages still arrive without it
        logger.debug("fmpy logger proxy unavailable", exc_info=True)
    return cb


def load(unzip_dir: str, guid: str, model_identifier: str, instance_name: str) -> FMU2Slave:
    """The FMU's binary loaded (not yet instantiated)."""
    return FMU2Slave(guid=guid, unzipDirectory=unzip_dir, modelIdentifier=model_identifier,
                     instanceName=instance_name)


def functions(slave: FMU2Slave) -> dict:
    """The raw ctypes functions of a loaded binary by name: they return the status itself."""
    return slave._functions
