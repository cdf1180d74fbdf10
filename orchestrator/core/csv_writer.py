"""Formatting CSV rows in a process of its own, off the co-simulation's hot path.

Each double is written as the shortest text that reads back to the same double (Python's
``repr``: ``0.003``, not ``0.0030000000000000001``), so a file is exact and readable. Formatting
costs about 1 µs a number, 20 µs a step for the CDPR recorder: as much as a fifth of a
co-simulation step. :class:`CsvWriterProcess` takes rows as raw doubles, sends them in chunks
through a pipe to a child process (``python -I -m orchestrator.core.csv_writer``, isolated) that formats and
writes them, so that on a machine with a second core the formatting runs beside the
co-simulation instead of inside it. The file is the same, byte for byte, as formatting the rows
in place. Rows sent are written even when the run fails or the parent dies: the child writes
until its input ends. The child runs in a session of its own and ignores SIGINT, so that Ctrl-C
on a terminal stops the run (which then closes the pipe) and not the writer. A child that
cannot write (a full disk, its process killed) makes the next :meth:`~CsvWriterProcess.write`,
:meth:`~CsvWriterProcess.flush` or :meth:`~CsvWriterProcess.close` raise :class:`OSError`
with the child's reason.
"""
from __future__ import annotations

import array
import signal
import struct
import subprocess
import sys
from pathlib import Path

from .child import python_module

#: The chunk header: the number of doubles that follow.
_HEADER = struct.Struct("<Q")


def format_rows(values, n_columns: int) -> str:
    """Rows of ``n_columns`` doubles (``values`` row after row) as CSV text, each row ending in
    a line feed, each double as the shortest text that reads back to it (``repr``)."""
    texts = list(map(repr, values))
    return "".join(",".join(texts[k:k + n_columns]) + "\n"
                   for k in range(0, len(texts) - n_columns + 1, n_columns))


class CsvWriterProcess:
    """Rows of doubles to a CSV file, formatted by a child process.

    Parameters
    ----------
    path : path
        The CSV file, written by the child (created or truncated).
    header : str
        Its first line, with its line end.
    n_columns : int
        Doubles per row.
    chunk_rows : int
        Rows sent to the child at once.
    """

    def __init__(self, path, header: str, n_columns: int, chunk_rows: int = 500):
        self.n_columns = n_columns
        self.chunk = array.array("d")
        self.chunk_values = chunk_rows * n_columns
        self._child = subprocess.Popen(python_module(__name__, path, n_columns),
                                       stdin=subprocess.PIPE, stderr=subprocess.PIPE,
                                       start_new_session=True)
        self._send(_HEADER.pack(len(header.encode()) | (1 << 63)) + header.encode())

    def _send(self, data: bytes, flush: bool = False) -> None:
        try:
            self._child.stdin.write(data)
            if flush:
                self._child.stdin.flush()
        except BrokenPipeError:  # the child has stopped: its reason
            raise self._failure() from None

    def _failure(self) -> OSError:
        errors = self._child.stderr.read().decode().strip()
        code = self._child.wait()
        if errors:
            last = errors.splitlines()[-1]
        else:
            last = f"killed by signal {-code}" if code < 0 else f"it exited with status {code}"
        return OSError(f"the CSV writer stopped: {last}")

    def write(self, values) -> None:
        """One row (a sequence of ``n_columns`` floats)."""
        self.chunk.extend(values)
        if len(self.chunk) >= self.chunk_values:
            self.flush()

    def flush(self) -> None:
        """Send the rows held so far."""
        if self.chunk:
            self._send(_HEADER.pack(len(self.chunk)) + self.chunk.tobytes(), flush=True)
            self.chunk = array.array("d")

    def close(self) -> None:
        """Send the rest and wait until the child has written everything.

        Raises
        ------
        OSError
            If the child could not write the file; the message is the child's.
        """
        try:
            self.flush()
        finally:
            try:
                self._child.stdin.close()
            except BrokenPipeError:
                pass  # the child failed: its message follows
        failure = self._failure()
        if self._child.returncode != 0:
            raise failure


def _read_exactly(stream, n: int) -> bytes:
    data = stream.read(n)
    return data if len(data) == n else b""


def main(argv=None) -> int:
    """The child: read chunks from standard input until it ends, write them formatted; a file
    that cannot be written is one line on standard error and exit status 1."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the input ends
    path, n_columns = (argv or sys.argv[1:])
    try:
        _write(Path(path), int(n_columns), sys.stdin.buffer)
    except OSError as exc:
        print(f"{path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0


def _write(path: Path, n_columns: int, stdin) -> None:
    with open(path, "w", newline="") as out:
        while head := _read_exactly(stdin, _HEADER.size):
            (n,) = _HEADER.unpack(head)
            if n >> 63:  # text, as it is
                out.write(_read_exactly(stdin, n & ~(1 << 63)).decode())
                continue
            values = array.array("d")
            values.frombytes(_read_exactly(stdin, 8 * n))
            out.write(format_rows(values, n_columns))
            out.flush()


if __name__ == "__main__":
    sys.exit(main())
