"""An FMU slave adapter over fmpy's ``FMU2Slave``.

Every failing FMI call becomes an :class:`~orchestrator.errors.FmuError` that names the
instance, the FMI function, the simulation time and what the FMU logged.
"""
from __future__ import annotations

import collections
import logging
import shutil
import tempfile
import weakref
from ctypes import byref
from dataclasses import dataclass
from pathlib import Path


from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real,
                       fmi2ValueReference)
from fmpy import calloc, free

from ..fmi_status import status_label
from .archive import verify as verify_archive
from .errors import CosimError, FmuError

logger = logging.getLogger(__name__)
_LEVELS = {0: logging.DEBUG, 1: logging.WARNING}

#: Live adapters by instance name: FMU log messages are routed by the name they carry.
_ADAPTERS: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_CALLBACKS = None


def _dispatch(env, instance, status, category, message):
    name = (instance or b"").decode("utf-8", "replace")
    category = (category or b"").decode("utf-8", "replace")
    message = (message or b"").decode("utf-8", "replace")
    adapter = _ADAPTERS.get(name)
    if adapter is not None:
        adapter._on_log(int(status), category, message)
    else:
        logging.getLogger("orchestrator.fmu").log(_LEVELS.get(int(status), logging.ERROR),
                                                  "%s: %s", name, message)


def _shared_callbacks():
    """One callback structure for every instance.

    fmpy's varargs-formatting logger proxy keeps a single Python logger for the whole process,
    so one structure per instance would send every message to the last instance created. The
    shared logger routes each message by the instance name the FMU passes with it.
    """
    global _CALLBACKS
    if _CALLBACKS is None:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(_dispatch)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(callbacks))
        except Exception:  # the proxy only formats varargs; messages still arrive without it
            logger.debug("fmpy logger proxy unavailable", exc_info=True)
        _CALLBACKS = callbacks
    return _CALLBACKS


class FmuFile:
    """An FMU archive, extracted once and shared by all its instances.

    Parameters
    ----------
    path : path
        The ``.fmu`` file.

    Raises
    ------
    ArchiveRefused
        Before anything is extracted, if the archive cannot be read whole or holds an entry
        that must not be extracted (:func:`orchestrator.core.archive.verify`).
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise CosimError(f"FMU file '{self.path}' does not exist")
        verify_archive(self.path)
        try:
            self.model_description = read_model_description(str(self.path))
        except Exception as exc:  # fmpy raises assorted types for a broken archive
            raise CosimError(f"FMU file '{self.path}' cannot be read: {exc}") from exc
        if self.model_description.coSimulation is None:
            raise CosimError(f"FMU file '{self.path}' does not support co-simulation")
        self._tmp = tempfile.mkdtemp(prefix=f"cosim_{self.path.stem}_")
        self.unzip_dir = extract(str(self.path), unzipdir=self._tmp)
        self.variables = {v.name: v for v in self.model_description.modelVariables}

    def cleanup(self) -> None:
        """Delete the extracted files."""
        shutil.rmtree(self._tmp, ignore_errors=True)


@dataclass(frozen=True)
class LogRecord:
    """One message logged by an FMU."""

    instance: str
    status: int
    category: str
    message: str

    def __str__(self):
        return f"[{status_label(self.status) or self.status}] {self.message}"


class SlaveAdapter:
    """One FMU instance, driven through fmpy.

    Parameters
    ----------
    name : str
        Instance name.
    fmu : FmuFile
        The extracted FMU.
    """

    def __init__(self, name: str, fmu: FmuFile):
        self.name = name
        self.fmu = fmu
        md = fmu.model_description
        self._slave = FMU2Slave(guid=md.guid, unzipDirectory=fmu.unzip_dir,
                                modelIdentifier=md.coSimulation.modelIdentifier,
                                instanceName=name)
        self._log = collections.deque(maxlen=50)
        self._pylog = logging.getLogger(f"orchestrator.fmu.{name}")
        self._callbacks = _shared_callbacks()
        _ADAPTERS[name] = self
        self.time: float | None = None
        self.instantiated = False

    # --- logging -------------------------------------------------------------------------
    def _on_log(self, status: int, category: str, message: str):
        record = LogRecord(self.name, status, category, message)
        if record.status >= 1:
            self._log.append(record)
        self._pylog.log(_LEVELS.get(record.status, logging.ERROR), "%s", record.message)

    def drain_log(self) -> list[str]:
        """Messages of warning level or worse since the last call, oldest first."""
        out = [str(r) for r in self._log]
        self._log.clear()
        return out

    def _call(self, call: str, fn, *args):
        try:
            return fn(*args)
        except FMICallException as exc:
            raise FmuError(self.name, call, self.time, str(exc), self.drain_log()) from None
        except OSError as exc:  # a crash inside the binary surfaces as an access violation
            raise FmuError(self.name, call, self.time, str(exc), self.drain_log()) from None

    # --- variables -----------------------------------------------------------------------
    def variable(self, name: str):
        """The model variable called ``name``; a clear error if there is none."""
        try:
            return self.fmu.variables[name]
        except KeyError:
            raise CosimError(f"FMU instance '{self.name}' ({self.fmu.path.name}) has no variable "
                             f"'{name}'") from None

    def _failed(self, call: str, status: int) -> FmuError:
        label = status_label(status) or "illegal status"
        return FmuError(self.name, call, self.time, f"{call} failed with status {status} ({label})",
                        self.drain_log())

    def real_reader(self, vrs):
        """A function that reads the Reals ``vrs`` and returns them as a list of floats.

        The value-reference and value buffers are allocated once, and the FMU's fmi2GetReal is
        called through ctypes directly (not through fmpy's logging wrapper); the status it
        returns is checked here, so an error still names the instance, the call and the time.
        """
        n = len(vrs)
        vr_buf = (fmi2ValueReference * n)(*vrs)
        val_buf = (fmi2Real * n)()
        raw, component = self._slave.dll.fmi2GetReal, self._slave.component

        def read():
            status = raw(component, vr_buf, n, val_buf)
            if status > 1:
                raise self._failed("fmi2GetReal", status)
            return val_buf[:]
        return read

    def real_writer(self, vrs):
        """A function that writes a sequence of floats to the Reals ``vrs`` (buffers reused)."""
        n = len(vrs)
        vr_buf = (fmi2ValueReference * n)(*vrs)
        val_buf = (fmi2Real * n)()
        raw, component = self._slave.dll.fmi2SetReal, self._slave.component

        def write(values):
            val_buf[:] = values
            status = raw(component, vr_buf, n, val_buf)
            if status > 1:
                raise self._failed("fmi2SetReal", status)
        return write

    def stepper(self):
        """A function ``step(time, step_size)`` that calls fmi2DoStep through ctypes directly."""
        raw, component = self._slave.dll.fmi2DoStep, self._slave.component

        def step(time, step_size):
            self.time = time
            status = raw(component, time, step_size, 1)
            if status > 1:
                raise self._failed("fmi2DoStep", status)
        return step

    def set_value(self, name: str, value) -> None:
        """Set one variable by name with the FMI type its model description declares."""
        var = self.variable(name)
        if var.type == "Real":
            self._call("fmi2SetReal", self._slave.setReal, [var.valueReference], [float(value)])
        elif var.type in ("Integer", "Enumeration"):
            self._call("fmi2SetInteger", self._slave.setInteger, [var.valueReference], [int(value)])
        elif var.type == "Boolean":
            self._call("fmi2SetBoolean", self._slave.setBoolean, [var.valueReference], [bool(value)])
        else:
            self._call("fmi2SetString", self._slave.setString, [var.valueReference], [str(value)])

    def get_value(self, name: str):
        """Read one variable by name."""
        var = self.variable(name)
        getter = {"Real": self._slave.getReal, "Integer": self._slave.getInteger,
                  "Enumeration": self._slave.getInteger, "Boolean": self._slave.getBoolean,
                  "String": self._slave.getString}[var.type]
        return self._call(f"fmi2Get{var.type}", getter, [var.valueReference])[0]

    # --- life cycle ----------------------------------------------------------------------
    def instantiate(self) -> None:
        try:
            self._slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception as exc:  # fmpy raises a bare Exception when fmi2Instantiate fails
            raise FmuError(self.name, "fmi2Instantiate", None, str(exc), self.drain_log()) from None
        self.instantiated = True

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        """Leave initialization mode; an error the FMU logged counts as a failure.

        pythonfmu FMUs cannot return fmi2Error, so ours report a failed initialization with an
        error-level message and fmi2OK (and refuse every step afterwards).
        """
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)
        if any(r.status >= 3 for r in self._log):
            raise FmuError(self.name, "fmi2ExitInitializationMode", self.time,
                           "the FMU logged an error", self.drain_log())

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self._call("fmi2DoStep", self._slave.doStep, time, step)

    def close(self) -> None:
        """Terminate and free the instance; never raises (it runs on error paths too)."""
        if not self.instantiated:
            return
        self.instantiated = False
        try:
            self._slave.terminate()
        except Exception:  # a failed FMU may refuse to terminate; freeing it is still right
            logger.debug("terminate of %s failed", self.name, exc_info=True)
        try:
            self._slave.freeInstance()
        except Exception:
            logger.warning("freeing FMU instance %s failed", self.name, exc_info=True)
