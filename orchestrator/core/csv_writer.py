"""Formatting CSV rows in a process of its own, off the co-simulation's hot path.

Formatting a row of doubles with ``%.17g`` (17 significant digits round-trip every double
exactly) costs about 1 µs a number, 20 µs a step for the CDPR recorder: as much as a fifth of a
co-simulation step. :class:`CsvWriterProcess` takes rows as raw doubles, sends them in chunks
through a pipe to a child process (``python -m orchestrator.core.csv_writer``) that formats and
writes them, so that on a machine with a second core the formatting runs beside the
co-simulation instead of inside it. The file is the same, byte for byte, as formatting the rows
in place. Rows sent are written even when the run fails or the parent dies: the child writes
until its input ends.
"""
from __future__ import annotations

import array
import struct
import subprocess
import sys
from pathlib import Path

from .child import python_module

#: The chunk header: the number of doubles that follow.
_HEADER = struct.Struct("<Q")


def row_format(n_columns: int) -> str:
    """The format of one row of ``n_columns`` doubles."""
    return ",".join(["%.17g"] * n_columns) + "\n"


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
                                       stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        self._send_text(header)

    def _send_text(self, text: str) -> None:
        data = text.encode()
        self._child.stdin.write(_HEADER.pack(len(data) | (1 << 63)) + data)

    def write(self, values) -> None:
        """One row (a sequence of ``n_columns`` floats)."""
        self.chunk.extend(values)
        if len(self.chunk) >= self.chunk_values:
            self.flush()

    def flush(self) -> None:
        """Send the rows held so far."""
        if self.chunk:
            self._child.stdin.write(_HEADER.pack(len(self.chunk)) + self.chunk.tobytes())
            self._child.stdin.flush()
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
            self._child.stdin.close()
        except BrokenPipeError:
            pass  # the child failed: its message follows
        errors = self._child.stderr.read().decode().strip()
        if self._child.wait() != 0:
            raise OSError(errors or f"the CSV writer exited with {self._child.returncode}")


def _read_exactly(stream, n: int) -> bytes:
    data = stream.read(n)
    return data if len(data) == n else b""


def main(argv=None) -> int:
    """The child: read chunks from standard input until it ends, write them formatted."""
    path, n_columns = (argv or sys.argv[1:])
    fmt = row_format(int(n_columns))
    stdin = sys.stdin.buffer
    with open(Path(path), "w", newline="") as out:
        while head := _read_exactly(stdin, _HEADER.size):
            (n,) = _HEADER.unpack(head)
            if n >> 63:  # text, as it is
                out.write(_read_exactly(stdin, n & ~(1 << 63)).decode())
                continue
            values = array.array("d")
            values.frombytes(_read_exactly(stdin, 8 * n))
            rows = len(values) // int(n_columns)
            out.write((fmt * rows) % tuple(values))
            out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
