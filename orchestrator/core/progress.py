"""Progress of a command made of a few long tasks (scenarios, poses, FMUs).

On a terminal it is a tqdm bar, as ``run``, ``study`` and ``tune`` show; where standard error
is not a terminal (a CI log, a pipe) it is one plain line per task done, so that a log still
tells how far a command got and what it was doing when it stopped.
"""
from __future__ import annotations

import sys


class TaskProgress:
    """Count ``total`` tasks of a command.

    Parameters
    ----------
    total : int
        Tasks the command will do.
    label : str
        What the command is, e.g. ``"reproduce"``; starts every plain line.
    unit : str
        What one task is, e.g. ``"scenario"``.
    enabled : bool
        False: show nothing (``--quiet``).
    stream : file, optional
        Where to write (standard error by default).
    """

    def __init__(self, total: int, label: str, unit: str, enabled: bool = True, stream=None):
        self.total, self.label, self.unit, self.done = total, label, unit, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self._bar = None
        if enabled and _is_terminal(self.stream):
            from tqdm import tqdm
            self._bar = tqdm(total=total, desc=label, unit=unit, file=self.stream,
                             dynamic_ncols=True, leave=False)

    def expect(self, total: int) -> None:
        """The number of tasks, where it is known only once the command has started."""
        self.total = total
        if self._bar is not None:
            self._bar.total = total
            self._bar.refresh()

    def note(self, what: str) -> None:
        """Say what is being done now, without counting a task (a bar's postfix; a plain line
        otherwise)."""
        if self._bar is not None:
            self._bar.set_postfix_str(what)
        elif self.enabled:
            print(f"{self.label}: {what}", file=self.stream, flush=True)

    def advance(self, what: str = "") -> None:
        """One task done; ``what`` names it."""
        self.done += 1
        if self._bar is not None:
            self._bar.set_postfix_str(what)
            self._bar.update(1)
        elif self.enabled:
            tail = f" ({what})" if what else ""
            print(f"{self.label}: {self.done}/{self.total} {self.unit}s done{tail}",
                  file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
