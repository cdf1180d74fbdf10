"""The ctypes binding of FMI 3.0 co-simulation: fmpy's ``FMU3Slave`` and its C types.

The master (:mod:`.slave`) and the compliance checker's FMI 3.0 worker
(:mod:`orchestrator.compliance.exercise_fmi3`) both load FMI 3.0 binaries through this module
and nowhere else. FMI 3.0 passes the log callback to ``fmi3InstantiateCoSimulation`` with no
varargs (FMI 3.0 §2.3.1), so each instance has a callback of its own and needs no proxy.
"""
from __future__ import annotations

import os
from ctypes import byref

from fmpy.fmi3 import (FMU3Slave, fmi3Boolean, fmi3Byte, fmi3FMUState, fmi3Float32, fmi3Float64,
                       fmi3InstanceEnvironment, fmi3Int8, fmi3Int16, fmi3Int32, fmi3Int64,
                       fmi3IntermediateUpdateCallback, fmi3LogMessageCallback, fmi3String,
                       fmi3UInt8, fmi3UInt16, fmi3UInt32, fmi3UInt64, fmi3ValueReference)

#: The C types of the binding.
ValueReference, Float64, Boolean, FMUState = fmi3ValueReference, fmi3Float64, fmi3Boolean, fmi3FMUState
#: FMI 3.0 type (element name) -> (C type, to a Python value) for fmi3Get/Set<type>; an
#: Enumeration is got and set as the Int64 it is (FMI 3.0 §2.4.7.5).
TYPES = {"Float32": (fmi3Float32, float), "Float64": (fmi3Float64, float),
         "Int8": (fmi3Int8, int), "UInt8": (fmi3UInt8, int), "Int16": (fmi3Int16, int),
         "UInt16": (fmi3UInt16, int), "Int32": (fmi3Int32, int), "UInt32": (fmi3UInt32, int),
         "Int64": (fmi3Int64, int), "UInt64": (fmi3UInt64, int),
         "Boolean": (fmi3Boolean, bool), "String": (fmi3String, lambda v: v)}
#: The function suffix of a variable's type: ``fmi3Get<suffix>``.
ACCESSOR = {**{t: t for t in TYPES}, "Enumeration": "Int64"}


def log_callback(log) -> fmi3LogMessageCallback:
    """``log(env, status, category, message)`` as an fmi3LogMessageCallback (the caller keeps
    it alive as long as the instance lives)."""
    return fmi3LogMessageCallback(log)


def load(unzip_dir: str, token: str, model_identifier: str, instance_name: str) -> FMU3Slave:
    """The FMU's binary loaded (not yet instantiated)."""
    return FMU3Slave(guid=token, unzipDirectory=unzip_dir, modelIdentifier=model_identifier,
                     instanceName=instance_name)


def functions(slave: FMU3Slave) -> dict:
    """The raw ctypes functions of a loaded binary by name: they return the status itself."""
    return slave._functions


def resource_path(unzip_dir: str) -> str:
    """``resourcePath`` of fmi3Instantiate*: the resources folder, with a trailing separator
    (FMI 3.0 §2.3.1)."""
    return os.path.join(unzip_dir, "resources") + os.path.sep


def instantiate(slave: FMU3Slave, name: str, log, *, logging_on: bool = True):
    """Call fmi3InstantiateCoSimulation without event mode or early return; the instance, or
    None when it returned NULL. ``log`` is an fmi3LogMessageCallback kept by the caller."""
    no_vrs = (fmi3ValueReference * 0)()
    inst = functions(slave)["fmi3InstantiateCoSimulation"](
        name.encode(), slave.guid.encode(), resource_path(slave.unzipDirectory).encode(),
        fmi3Boolean(False), fmi3Boolean(logging_on), fmi3Boolean(False), fmi3Boolean(False),
        no_vrs, 0, fmi3InstanceEnvironment(), log, fmi3IntermediateUpdateCallback())
    return inst or None


class StepResult:
    """The four outputs of fmi3DoStep, buffers reused from call to call."""

    __slots__ = ("event", "terminate", "early", "last_time", "refs")

    def __init__(self):
        self.event, self.terminate, self.early = fmi3Boolean(), fmi3Boolean(), fmi3Boolean()
        self.last_time = fmi3Float64()
        self.refs = (byref(self.event), byref(self.terminate), byref(self.early),
                     byref(self.last_time))
