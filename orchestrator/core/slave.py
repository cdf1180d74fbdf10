"""The slaves of the core: :class:`Fmi2Slave` over fmpy's ``FMU2Slave`` and :class:`Fmi3Slave`
over its ``FMU3Slave``, both implementing :class:`~.protocol.Slave`; :func:`open_slave` picks the
one an FMU's ``fmiVersion`` calls for.

Every failing FMI call becomes an :class:`~orchestrator.errors.FmuError` that names the
instance, the FMI function, the simulation time and what the FMU logged.
"""
from __future__ import annotations

import collections
import logging
import shutil
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path


from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

from ..fmi_status import ERROR, WARNING, status_label, status_name
from . import fmi2_binding, fmi3_binding
from .archive import verify as verify_archive
from .errors import CosimError, FmuError
from .protocol import Slave, variable_of

logger = logging.getLogger(__name__)
_LEVELS = {0: logging.DEBUG, 1: logging.WARNING}

#: Live FMI 2.0 slaves by instance name: FMU log messages are routed by the name they carry.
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
    """One callback structure for every FMI 2.0 instance.

    fmpy's varargs-formatting logger proxy keeps a single Python logger for the whole process,
    so one structure per instance would send every message to the last instance created. The
    shared logger routes each message by the instance name the FMU passes with it.
    """
    global _CALLBACKS
    if _CALLBACKS is None:
        _CALLBACKS = fmi2_binding.callbacks(_dispatch)
    return _CALLBACKS


#: fmiVersion attribute -> the standard's major version the master runs.
FMI_VERSIONS = {"2.0": 2, "3.0": 3}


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
        version = self.model_description.fmiVersion
        if version not in FMI_VERSIONS:
            raise CosimError(f"FMU file '{self.path}' has fmiVersion {version!r}; the master "
                             f"runs {' and '.join(FMI_VERSIONS)}")
        #: 2 or 3.
        self.fmi = FMI_VERSIONS[version]
        self._tmp = tempfile.mkdtemp(prefix=f"cosim_{self.path.stem}_")
        self.unzip_dir = extract(str(self.path), unzipdir=self._tmp)
        #: Variable name -> fmpy ModelVariable (what the application's checks read).
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        #: Variable name -> the core's :class:`~.protocol.Variable`.
        self.core_variables = {n: variable_of(v) for n, v in self.variables.items()}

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


class _Instance(Slave):
    """What both slaves share: the log, the variables, the errors.

    Parameters
    ----------
    name : str
        Instance name.
    fmu : FmuFile
        The extracted FMU.
    """

    fmi = 0

    def __init__(self, name: str, fmu: FmuFile):
        self.name = name
        self.fmu = fmu
        self.variables = fmu.core_variables
        self._log = collections.deque(maxlen=50)
        self._pylog = logging.getLogger(f"orchestrator.fmu.{name}")
        self.time: float | None = None
        self.instantiated = False

    # --- logging -------------------------------------------------------------------------
    def _on_log(self, status: int, category: str, message: str):
        record = LogRecord(self.name, status, category, message)
        if record.status >= WARNING:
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

    def _logged_error(self, call: str) -> None:
        """An error the FMU logged counts as a failure of ``call``.

        pythonfmu FMUs cannot return an error status, so ours report a failed initialization
        with an error-level message and OK (and refuse every step afterwards).
        """
        if any(r.status >= ERROR for r in self._log):
            raise FmuError(self.name, call, self.time, "the FMU logged an error",
                           self.drain_log())

    # --- variables -----------------------------------------------------------------------
    def variable(self, name: str):
        """The model variable called ``name``; a clear error if there is none."""
        try:
            return self.variables[name]
        except KeyError:
            raise CosimError(f"FMU instance '{self.name}' ({self.fmu.path.name}) has no variable "
                             f"'{name}'") from None

    def _failed(self, call: str, status: int) -> FmuError:
        label = status_label(status) or "illegal status"
        return FmuError(self.name, call, self.time, f"{call} failed with status {status} ({label})",
                        self.drain_log())

    def has_feedthrough(self, names) -> bool:
        """True if any of ``names`` is an output that depends directly on an input."""
        deps = {u.variable.name: u.dependencies for u in self.fmu.model_description.outputs}
        for name in names:
            if name in deps:
                d = deps[name]
                # No dependencies attribute means 'may depend on every input' (FMI 2.0 §2.2.8,
                # FMI 3.0 §2.4.8).
                if d is None or any(v.causality == "input" for v in d):
                    return True
        return False


class Fmi2Slave(_Instance):
    """One FMI 2.0 co-simulation instance, driven through :mod:`.fmi2_binding`."""

    fmi = 2

    def __init__(self, name: str, fmu: FmuFile):
        super().__init__(name, fmu)
        md = fmu.model_description
        self._slave = fmi2_binding.load(fmu.unzip_dir, md.guid, md.coSimulation.modelIdentifier,
                                        name)
        self._raw = fmi2_binding.functions(self._slave)
        self._callbacks = _shared_callbacks()
        _ADAPTERS[name] = self

    def real_reader(self, vrs):
        """A function that reads the Reals ``vrs`` and returns them as a list of floats.

        The value-reference and value buffers are allocated once, and the FMU's fmi2GetReal is
        called through ctypes directly (not through fmpy's logging wrapper); the status it
        returns is checked here, so an error still names the instance, the call and the time.
        """
        n = len(vrs)
        vr_buf = (fmi2_binding.ValueReference * n)(*vrs)
        val_buf = (fmi2_binding.Real * n)()
        raw, component = self._raw["fmi2GetReal"], self._slave.component

        def read():
            status = raw(component, vr_buf, n, val_buf)
            if status > WARNING:
                raise self._failed("fmi2GetReal", status)
            return val_buf[:]
        return read

    def real_writer(self, vrs):
        """A function that writes a sequence of floats to the Reals ``vrs`` (buffers reused)."""
        n = len(vrs)
        vr_buf = (fmi2_binding.ValueReference * n)(*vrs)
        val_buf = (fmi2_binding.Real * n)()
        raw, component = self._raw["fmi2SetReal"], self._slave.component

        def write(values):
            val_buf[:] = values
            status = raw(component, vr_buf, n, val_buf)
            if status > WARNING:
                raise self._failed("fmi2SetReal", status)
        return write

    def stepper(self):
        """A function ``step(time, step_size)`` that calls fmi2DoStep through ctypes directly."""
        raw, component = self._raw["fmi2DoStep"], self._slave.component

        def step(time, step_size):
            self.time = time
            status = raw(component, time, step_size, 1)
            if status > WARNING:
                raise self._failed("fmi2DoStep", status)
        return step

    def set_value(self, name: str, value) -> None:
        """Set one variable by name with the FMI type its model description declares."""
        var = self.variable(name)
        vr = var.value_reference
        if var.type == "Real":
            self._call("fmi2SetReal", self._slave.setReal, [vr], [float(value)])
        elif var.type in ("Integer", "Enumeration"):
            self._call("fmi2SetInteger", self._slave.setInteger, [vr], [int(value)])
        elif var.type == "Boolean":
            self._call("fmi2SetBoolean", self._slave.setBoolean, [vr], [bool(value)])
        else:
            self._call("fmi2SetString", self._slave.setString, [vr], [str(value)])

    def get_value(self, name: str):
        """Read one variable by name."""
        var = self.variable(name)
        getter = {"Real": self._slave.getReal, "Integer": self._slave.getInteger,
                  "Enumeration": self._slave.getInteger, "Boolean": self._slave.getBoolean,
                  "String": self._slave.getString}[var.type]
        return self._call(f"fmi2Get{var.type}", getter, [var.value_reference])[0]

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
        """Leave initialization mode; an error the FMU logged counts as a failure."""
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)
        self._logged_error("fmi2ExitInitializationMode")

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


#: The FMI 2.0 slave under the name the core gave it first.
SlaveAdapter = Fmi2Slave


class Fmi3Slave(_Instance):
    """One FMI 3.0 co-simulation instance, driven through :mod:`.fmi3_binding`.

    FMI 3.0 has no fmi3SetupExperiment: the start and stop time given to :meth:`setup` go to
    fmi3EnterInitializationMode (FMI 3.0 §2.3.2). The instance is made without event mode and
    without early return, so every fmi3DoStep either completes its step or fails
    (FMI 3.0 §4.2.1); a step that asks to terminate the simulation is a failure too.
    """

    fmi = 3

    def __init__(self, name: str, fmu: FmuFile):
        super().__init__(name, fmu)
        md = fmu.model_description
        self._slave = fmi3_binding.load(fmu.unzip_dir, md.guid, md.coSimulation.modelIdentifier,
                                        name)
        self._raw = fmi3_binding.functions(self._slave)
        self._instance = None
        self._log_cb = fmi3_binding.log_callback(self._receive)
        self._experiment = (0.0, None)
        self._by_vr = {(v.value_reference, v.type): v for v in self.variables.values()}

    def _receive(self, env, status, category, message):
        try:
            self._on_log(int(status), (category or b"").decode("utf-8", "replace"),
                         (message or b"").decode("utf-8", "replace"))
        except Exception:  # never let an exception into the FMU
            pass

    def _check(self, call: str, status: int) -> None:
        if status > WARNING:
            raise FmuError(self.name, call, self.time,
                           f"{call} failed with status {status} ({status_name(status, 3)})",
                           self.drain_log())

    def _float_groups(self, vrs):
        """(type, positions, C array type) per float type among ``vrs`` (Float64 first)."""
        kinds = {}
        for k, vr in enumerate(vrs):
            kind = "Float64" if (vr, "Float64") in self._by_vr else (
                "Float32" if (vr, "Float32") in self._by_vr else None)
            if kind is None:
                raise CosimError(f"FMU instance '{self.name}' ({self.fmu.path.name}) has no "
                                 f"Float64 or Float32 variable of value reference {vr}")
            kinds.setdefault(kind, []).append(k)
        return kinds

    def real_reader(self, vrs):
        """A function that reads the Float64 (or Float32) values ``vrs`` as a list of floats,
        through fmi3GetFloat64 directly (buffers allocated once)."""
        groups = self._float_groups(vrs)
        if list(groups) in ([], ["Float64"]):
            n = len(vrs)
            vr_buf = (fmi3_binding.ValueReference * n)(*vrs)
            val_buf = (fmi3_binding.Float64 * n)()
            raw, instance = self._raw["fmi3GetFloat64"], self._instance

            def read():
                status = raw(instance, vr_buf, n, val_buf, n)
                if status > WARNING:
                    raise self._failed("fmi3GetFloat64", status)
                return val_buf[:]
            return read
        parts = [(kind, positions, self._array_reader(kind, [vrs[k] for k in positions]))
                 for kind, positions in groups.items()]
        n = len(vrs)

        def read_mixed():
            out = [0.0] * n
            for _kind, positions, part in parts:
                for k, value in zip(positions, part()):
                    out[k] = value
            return out
        return read_mixed

    def _array_reader(self, kind, vrs):
        n = len(vrs)
        vr_buf = (fmi3_binding.ValueReference * n)(*vrs)
        val_buf = (fmi3_binding.TYPES[kind][0] * n)()
        raw, instance, call = self._raw[f"fmi3Get{kind}"], self._instance, f"fmi3Get{kind}"

        def read():
            status = raw(instance, vr_buf, n, val_buf, n)
            if status > WARNING:
                raise self._failed(call, status)
            return [float(v) for v in val_buf]
        return read

    def real_writer(self, vrs):
        """A function that writes a sequence of floats to the Float64 (or Float32) ``vrs``."""
        groups = self._float_groups(vrs)
        writers = []
        for kind, positions in groups.items():
            n = len(positions)
            vr_buf = (fmi3_binding.ValueReference * n)(*[vrs[k] for k in positions])
            val_buf = (fmi3_binding.TYPES[kind][0] * n)()
            writers.append((self._raw[f"fmi3Set{kind}"], f"fmi3Set{kind}", positions, vr_buf,
                            val_buf, n))
        instance = self._instance

        def write(values):
            for raw, call, positions, vr_buf, val_buf, n in writers:
                val_buf[:] = [values[k] for k in positions]
                status = raw(instance, vr_buf, n, val_buf, n)
                if status > WARNING:
                    raise self._failed(call, status)
        return write

    def stepper(self):
        """A function ``step(time, step_size)`` that calls fmi3DoStep through ctypes directly."""
        raw, instance, result = self._raw["fmi3DoStep"], self._instance, fmi3_binding.StepResult()
        event, terminate, early, last = result.refs

        def step(time, step_size):
            self.time = time
            status = raw(instance, time, step_size, True, event, terminate, early, last)
            if status > WARNING:
                raise self._failed("fmi3DoStep", status)
            if result.terminate.value:
                raise FmuError(self.name, "fmi3DoStep", time, "the FMU asked to terminate the "
                               "simulation (terminateSimulation = fmi3True)", self.drain_log())
        return step

    def _typed(self, name: str):
        var = self.variable(name)
        if var.type not in fmi3_binding.ACCESSOR:
            raise CosimError(f"FMU instance '{self.name}': variable '{name}' is a {var.type}, "
                             f"which the master does not get or set")
        return var, fmi3_binding.ACCESSOR[var.type]

    def set_value(self, name: str, value) -> None:
        """Set one variable by name with the FMI 3.0 type its model description declares."""
        var, kind = self._typed(name)
        ctype, _py = fmi3_binding.TYPES[kind]
        if kind == "String":
            value = str(value).encode()
        elif kind == "Boolean":
            value = bool(value)
        elif kind.startswith(("Float",)):
            value = float(value)
        else:
            value = int(value)
        vr = (fmi3_binding.ValueReference * 1)(var.value_reference)
        self._check(f"fmi3Set{kind}", self._raw[f"fmi3Set{kind}"](
            self._instance, vr, 1, (ctype * 1)(value), 1))

    def get_value(self, name: str):
        """Read one variable by name."""
        var, kind = self._typed(name)
        ctype, py = fmi3_binding.TYPES[kind]
        vr = (fmi3_binding.ValueReference * 1)(var.value_reference)
        out = (ctype * 1)()
        self._check(f"fmi3Get{kind}", self._raw[f"fmi3Get{kind}"](self._instance, vr, 1, out, 1))
        value = py(out[0])
        return value.decode("utf-8", "replace") if kind == "String" else value

    # --- life cycle ----------------------------------------------------------------------
    def instantiate(self) -> None:
        try:
            self._instance = fmi3_binding.instantiate(self._slave, self.name, self._log_cb)
        except OSError as exc:
            raise FmuError(self.name, "fmi3InstantiateCoSimulation", None, str(exc),
                           self.drain_log()) from None
        if self._instance is None:
            raise FmuError(self.name, "fmi3InstantiateCoSimulation", None, "returned NULL",
                           self.drain_log())
        self._slave.component = self._instance
        self.instantiated = True

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        self._experiment = (start_time, stop_time)

    def enter_initialization(self) -> None:
        start, stop = self._experiment
        self._check("fmi3EnterInitializationMode", self._raw["fmi3EnterInitializationMode"](
            self._instance, False, 0.0, start, stop is not None, 0.0 if stop is None else stop))

    def exit_initialization(self) -> None:
        """Leave initialization mode (into step mode); an error the FMU logged counts as a
        failure."""
        self._check("fmi3ExitInitializationMode",
                    self._raw["fmi3ExitInitializationMode"](self._instance))
        self._logged_error("fmi3ExitInitializationMode")

    def do_step(self, time: float, step: float) -> None:
        self.stepper()(time, step)

    def close(self) -> None:
        """Terminate and free the instance; never raises (it runs on error paths too)."""
        if not self.instantiated:
            return
        self.instantiated = False
        try:
            self._raw["fmi3Terminate"](self._instance)
        except Exception:  # a failed FMU may refuse to terminate; freeing it is still right
            logger.debug("terminate of %s failed", self.name, exc_info=True)
        try:
            self._slave.freeInstance()
        except Exception:
            logger.warning("freeing FMU instance %s failed", self.name, exc_info=True)
        self._instance = None


def open_slave(name: str, fmu: FmuFile) -> Slave:
    """The slave of the FMU's FMI version: :class:`Fmi2Slave` or :class:`Fmi3Slave`."""
    return (Fmi3Slave if fmu.fmi == 3 else Fmi2Slave)(name, fmu)
