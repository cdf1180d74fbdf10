"""Observers, called by the execution after initialization and after every step."""
from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import numpy as np

from .csv_writer import CsvWriterProcess


class Observer:
    """Base observer: reads nothing, does nothing. Subclasses override what they need."""

    def describe(self) -> str:
        """What this observer is, for messages."""
        return type(self).__name__

    def reads(self) -> list[tuple[str, str]]:
        """The (instance, variable) pairs this observer reads; the algorithm keeps them fresh."""
        return []

    def start(self, n_steps: int, algorithm) -> None:
        """Called once, after initialization, before the first step."""

    def observe(self, step: int, time: float, algorithm) -> None:
        """Called at t0 (step 0) and after every step, with the values of ``time``."""

    def finish(self, outcome) -> None:
        """Called once at the end, also when the run failed."""


class CsvRecorder(Observer):
    """Streams chosen variables to a CSV file as the run goes (bounded memory).

    The rows go, as raw doubles, to a child process that formats and writes them
    (:class:`~.csv_writer.CsvWriterProcess`), in chunks of ``flush_every`` rows, so the
    formatting does not slow the steps; a run that fails keeps what it had recorded.

    Parameters
    ----------
    path : path
        CSV file to write; its folder is created.
    variables : sequence of (instance, variable)
        Columns after ``time``, named ``instance.variable``.
    flush_every : int
        Rows between flushes.
    """

    def __init__(self, path, variables, flush_every: int = 500):
        self.path = Path(path)
        self.variables = list(variables)
        self.flush_every = flush_every
        self._writer = None
        self._columns = None
        self.rows = 0

    def describe(self):
        return f"the CSV recorder of '{self.path}'"

    def reads(self):
        return list(self.variables)

    def start(self, n_steps, algorithm):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        header = io.StringIO()
        csv.writer(header).writerow(["time"] + [f"{i}.{n}" for i, n in self.variables])
        self._writer = CsvWriterProcess(self.path, header.getvalue(),
                                        len(self.variables) + 1, self.flush_every)
        self._columns = algorithm.columns(self.variables)

    def observe(self, step, time, algorithm):
        self._writer.write((time, *algorithm.gather(self._columns)))
        self.rows += 1

    def finish(self, outcome):
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()


class TimeSeriesObserver(Observer):
    """Keeps chosen variables in memory at every communication point, as libcosim's
    time-series observer does; a run that fails keeps the rows observed until then.

    Parameters
    ----------
    variables : sequence of (instance, variable)
        The series, named ``instance.variable``; ``time`` comes first.
    """

    def __init__(self, variables):
        self.variables = list(variables)
        self._columns = None
        self._data = np.empty((0, len(self.variables) + 1))
        self.rows = 0

    def reads(self):
        return list(self.variables)

    def start(self, n_steps, algorithm):
        self._columns = algorithm.columns(self.variables)
        self._data = np.empty((n_steps + 1, len(self.variables) + 1))
        self.rows = 0

    def observe(self, step, time, algorithm):
        row = self._data[self.rows]
        row[0] = time
        row[1:] = algorithm.gather(self._columns)
        self.rows += 1

    def series(self) -> dict:
        """Name -> 1-D array of the rows observed: ``time``, then ``instance.variable``."""
        names = ["time"] + [f"{i}.{n}" for i, n in self.variables]
        return {name: self._data[:self.rows, k].copy() for k, name in enumerate(names)}


class ProgressObserver(Observer):
    """A tqdm progress bar, shown only when standard error is a terminal."""

    def __init__(self, label: str = "co-simulation", stream=None):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self._bar = None

    def start(self, n_steps, algorithm):
        if getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm
            self._bar = tqdm(total=n_steps, desc=self.label, unit="step", file=self.stream,
                             mininterval=0.5)

    def observe(self, step, time, algorithm):
        if self._bar is not None and step > 0:
            self._bar.update(1)

    def finish(self, outcome):
        if self._bar is not None:
            self._bar.close()
            self._bar = None
