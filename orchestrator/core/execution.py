"""The execution: it owns time, initializes the system, steps it and calls the observers."""
from __future__ import annotations

import logging
import math
import signal
import threading
import time as wallclock
from dataclasses import dataclass, field

from fmpy import read_model_description

from .archive import verify as verify_archive
from .errors import CosimError, FmuError, Interrupted, ObserverError
from .protocol import Slave
from .slave import FmuFile, open_slave
from .system import System, check_system

logger = logging.getLogger(__name__)


@dataclass
class Outcome:
    """How a run ended.

    Attributes
    ----------
    status : str
        ``"completed"``, ``"failed"`` or ``"interrupted"`` (Ctrl-C).
    steps : int
        Communication steps completed.
    time : float
        Simulation time reached [s].
    wall_time_s : float
        Wall-clock duration of initialization and stepping [s].
    error : dict or None
        For a run that did not complete: message, instance, FMI call and time.
    """

    status: str = "completed"
    steps: int = 0
    time: float = 0.0
    wall_time_s: float = 0.0
    error: dict | None = None
    values_at_init: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"status": self.status, "steps": self.steps, "time_reached_s": self.time,
                "wall_time_s": self.wall_time_s, "error": self.error,
                "values_at_init": self.values_at_init}


def step_count(start: float, stop: float, step: float) -> int:
    """Number of steps n with t0 + n h = stop; an error if stop - t0 is not a multiple of h."""
    if not step > 0.0:
        raise CosimError(f"step size {step!r} s must be > 0")
    ratio = (stop - start) / step
    if not math.isfinite(ratio):
        raise CosimError(f"({stop!r} s - {start!r} s) / {step!r} s is not a finite number of steps")
    n = round(ratio)
    if n < 1 or abs(start + n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise CosimError(f"stop time {stop!r} s is not start time {start!r} s plus a positive "
                         f"whole number of steps of {step!r} s")
    return n


class _StopRequest:
    """Ctrl-C (SIGINT) during a run, when it runs in the main thread with Python's own handler.

    The first SIGINT only asks the run to stop at the next communication point, so that the
    interrupt never lands inside an FMU (a Python slave would report it as its own failure);
    a second one interrupts at once, and what the FMU then reports counts as the interrupt.
    """

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> "_StopRequest":
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


class Execution:
    """Runs a :class:`System` with a coupling algorithm from ``start_time`` to ``stop_time``.

    Parameters
    ----------
    system : System
        FMUs, connections and order.
    algorithm : Algorithm
        Coupling algorithm (not yet set up).
    start_time, stop_time, step_size : float
        Time grid t_k = start_time + k step_size [s].
    parameters : dict
        Instance name -> {variable name: value}, set before initialization.
    observers : sequence of Observer
        Called after initialization and after each step; each declares the variables it
        reads (:meth:`~orchestrator.core.observers.Observer.reads`).
    """

    TIME_GRIDS = ("exact", "nanoseconds")

    def __init__(self, system: System, algorithm, start_time: float, stop_time: float,
                 step_size: float, parameters=None, observers=(), time_grid: str = "exact"):
        self.system = system
        self.algorithm = algorithm
        self.start_time, self.stop_time, self.step_size = start_time, stop_time, step_size
        self.n_steps = step_count(start_time, stop_time, step_size)
        self.parameters = dict(parameters or {})
        self.observers = list(observers)
        self._checked = False
        self.slaves: dict[str, Slave] = {}
        self._files: dict = {}
        if time_grid not in self.TIME_GRIDS:
            raise CosimError(f"time_grid = {time_grid!r}; allowed: {', '.join(self.TIME_GRIDS)}")
        self.time_grid = time_grid
        self._t0_ns = round(start_time * 1e9)
        self._h_ns = round(step_size * 1e9)

    def time_of(self, k: int) -> float:
        """Communication point k, never a running sum.

        ``exact``: t0 + k h. ``nanoseconds``: (t0 + k h) counted in integer nanoseconds and
        converted to seconds, as libcosim does; its steps t_(k+1) - t_k then differ from h in
        the last bits.
        """
        if self.time_grid == "nanoseconds":
            return (self._t0_ns + k * self._h_ns) / 1e9
        return self.start_time + k * self.step_size

    def step_of(self, k: int) -> float:
        """Length of step k [s]."""
        if self.time_grid == "nanoseconds":
            return self.time_of(k + 1) - self.time_of(k)
        return self.step_size

    @property
    def watched(self) -> dict:
        """Instance name -> the variables the observers read, in order, each once."""
        out: dict[str, list[str]] = {}
        for obs in self.observers:
            for inst, name in obs.reads():
                if name not in out.setdefault(inst, []):
                    out[inst].append(name)
        return out

    def check(self, variables: dict | None = None) -> None:
        """Check the system against the FMUs' model descriptions, before anything is loaded.

        ``variables`` (instance -> {name: fmpy ScalarVariable}) saves reading the model
        descriptions again when the caller has read them.

        Raises
        ------
        InterfaceError
            Listing every interface and connection mismatch.
        CosimError
            If a model description cannot be read, or an FMU's archive is refused
            (:class:`~orchestrator.core.archive.ArchiveRefused`: unreadable, or an entry that
            must not be extracted).
        """
        for path in dict.fromkeys(map(str, self.system.fmus.values())):
            verify_archive(path)
        if variables is None:
            variables = {}
            for inst, path in self.system.fmus.items():
                try:
                    md = read_model_description(str(path))
                except Exception as exc:  # fmpy raises assorted types for a broken archive
                    raise CosimError(f"FMU '{path}' for instance '{inst}' cannot be read: {exc}") from exc
                variables[inst] = {v.name: v for v in md.modelVariables}
        check_system(self.system, variables)
        self._checked = True

    def _load(self) -> None:
        for inst in self.system.order:
            path = str(self.system.fmus[inst])
            if path not in self._files:
                self._files[path] = FmuFile(path)
            try:
                self.slaves[inst] = open_slave(inst, self._files[path])
            except Exception as exc:  # fmpy raises a bare Exception for a missing binary
                raise CosimError(f"FMU '{path}' for instance '{inst}' cannot be loaded: {exc}") from exc
        if not self._checked:  # one check per run: at load unless check() ran before
            check_system(self.system, {k: s.fmu.variables for k, s in self.slaves.items()})
            self._checked = True

    def _initialize(self, outcome: Outcome) -> None:
        for inst in self.system.order:
            self.slaves[inst].instantiate()
            self.slaves[inst].setup(self.start_time, self.stop_time)
            for name, value in self.parameters.get(inst, {}).items():
                self.slaves[inst].set_value(name, value)
        for inst in self.system.order:
            for c in self.system.init_couplings:
                if c.target == inst:
                    value = self.slaves[c.source].get_value(c.source_var)
                    self.slaves[inst].set_value(c.target_var, value)
                    outcome.values_at_init[f"{inst}.{c.target_var}"] = value
            self.slaves[inst].enter_initialization()
            self.slaves[inst].exit_initialization()

    def run(self) -> Outcome:
        """Initialize, step to the stop time, and always finish observers and free the FMUs.

        A run whose FMU or observer fails returns its outcome (status ``"failed"``, the error);
        an observer that fails to finish (a CSV file not written) fails the run too.

        Raises
        ------
        Interrupted
            On Ctrl-C (in the main thread: at the next communication point), after the
            observers finished with the rows reached; its ``outcome`` says where.
        """
        outcome = Outcome(time=self.start_time)
        started = wallclock.perf_counter()
        k = 0
        with _StopRequest() as stop:
            try:
                self._load()
                self._initialize(outcome)
                self.algorithm.setup(self.slaves, self.system.connections, self.system.order,
                                     self.watched)
                self.algorithm.initialize()
                for obs in self.observers:
                    try:
                        obs.start(self.n_steps, self.algorithm)
                    except CosimError:
                        raise
                    except Exception as exc:  # a recorder that cannot open its file
                        raise ObserverError(f"{obs.describe()} could not start: {exc}") from exc
                self._observe(0, self.start_time)
                step, observers, algorithm = self.algorithm.step, self.observers, self.algorithm
                exact, t0, h = self.time_grid == "exact", self.start_time, self.step_size
                t = self.time_of(0)
                for k in range(self.n_steps):
                    if stop.requested:
                        raise KeyboardInterrupt
                    # the same numbers as time_of and step_of, without their calls
                    t_next = t0 + (k + 1) * h if exact else self.time_of(k + 1)
                    step(t, h if exact else t_next - t)
                    outcome.steps = k + 1
                    outcome.time = t = t_next
                    # _observe inlined (a try per run, not a call and a try per observer and
                    # step: its cost is per step); it must stay the same as _observe
                    try:
                        for obs in observers:
                            obs.observe(k + 1, t, algorithm)
                    except CosimError:
                        raise
                    except Exception as exc:
                        raise ObserverError(f"{obs.describe()} failed at t = {t:.6g} s: "
                                            f"{exc}") from exc
            except KeyboardInterrupt:
                self._interrupted(outcome)
            except FmuError as exc:
                if stop.requested:  # a second Ctrl-C, raised inside the FMU's own code
                    self._interrupted(outcome)
                else:
                    outcome.status = "failed"
                    outcome.error = {"message": str(exc), "instance": exc.instance,
                                     "call": exc.call, "time": exc.time,
                                     "fmu_log": exc.messages}
                    logger.info("run stopped: %s", exc)  # the outcome carries the error
            except CosimError as exc:
                outcome.status = "failed"
                outcome.error = {"message": str(exc), "instance": None, "call": None,
                                 "time": outcome.time}
                logger.info("run stopped: %s", exc)
            finally:
                for obs in self.observers:
                    try:
                        obs.finish(outcome)
                    except Exception as exc:  # what it was to keep is lost: the run failed
                        self._observer_failed(outcome, f"{obs.describe()} failed: {exc}")
                # the observers' work counts: a recorder that writes after the steps is waited for
                outcome.wall_time_s = wallclock.perf_counter() - started
                self._release()
        if outcome.status == "interrupted":
            exc = Interrupted(outcome.error["message"])
            exc.outcome = outcome
            raise exc
        return outcome

    def _observe(self, step: int, time: float) -> None:
        for obs in self.observers:
            try:
                obs.observe(step, time, self.algorithm)
            except CosimError:
                raise
            except Exception as exc:
                raise ObserverError(f"{obs.describe()} failed at t = {time:.6g} s: {exc}") from exc

    @staticmethod
    def _interrupted(outcome: Outcome) -> None:
        outcome.status = "interrupted"
        outcome.error = {"message": f"interrupted at t = {outcome.time:.6g} s after "
                                    f"{outcome.steps} steps", "instance": None, "call": None,
                         "time": outcome.time}
        logger.info("run interrupted at t = %g s", outcome.time)

    @staticmethod
    def _observer_failed(outcome: Outcome, message: str) -> None:
        logger.info("run failed: %s", message)
        if outcome.status == "completed":
            outcome.status = "failed"
            outcome.error = {"message": message, "instance": None, "call": None,
                             "time": outcome.time}
        else:  # the first reason stays; this one is added
            outcome.error["message"] += f"; also, {message}"

    def initial_values(self) -> dict:
        """Initialize the system as a run does, return the values the init couplings copied.

        Keys are ``instance.variable`` of the coupling targets. Nothing is stepped and the FMUs
        are freed again; an FMU failure raises :class:`~orchestrator.errors.FmuError`.
        """
        outcome = Outcome(time=self.start_time)
        try:
            self._load()
            self._initialize(outcome)
        finally:
            self._release()
        return outcome.values_at_init

    def _release(self) -> None:
        for slave in self.slaves.values():
            slave.close()
        for f in self._files.values():
            f.cleanup()
