"""The CSV recorder's writer process: the bytes of in-place formatting, and nothing lost."""
from __future__ import annotations

import math
import random

import pytest

from orchestrator.core.csv_writer import CsvWriterProcess


def rows(n, columns, seed=1):
    rng = random.Random(seed)
    specials = [0.0, -0.0, 1e-300, -1.7976931348623157e308, 0.1, 1 / 3, 5e-324]
    return [[rng.choice(specials) if rng.random() < 0.2 else rng.uniform(-1e3, 1e3) * 10 ** rng.randint(-12, 12)
             for _ in range(columns)] for _ in range(n)]


def _is_shortest(text: str, value: float) -> bool:
    """True when ``text`` reads back to ``value`` and no text of fewer significant digits does
    (judged by '%.Ng' formatting, independent of the writer's ``repr``)."""
    if float(text) != value and not (math.isnan(value) and math.isnan(float(text))):
        return False
    if not math.isfinite(value) or value == 0.0:
        return True
    digits = len(text.lower().split("e")[0].replace("-", "").replace(".", "").strip("0"))
    return all(float("%.*g" % (p, value)) != value for p in range(1, digits))


def test_the_file_holds_every_double_exactly_in_its_shortest_text(tmp_path):
    """1234 rows of 7 doubles (chunks of 100, a partial last one): every value parses back to
    the same double, and no shorter decimal would (so 0.003 is '0.003', not
    '0.0030000000000000001' as '%.17g' wrote it)."""
    data = rows(1234, 7) + [[0.003, 1e-3 * 3, 0.1 + 0.2, 1e22, 5e-324, -0.0, 15.0]]
    writer = CsvWriterProcess(tmp_path / "out.csv", "a,b,c,d,e,f,g\r\n", 7, chunk_rows=100)
    for row in data:
        writer.write(row)
    writer.close()
    text = (tmp_path / "out.csv").read_bytes().decode()
    lines = text.splitlines()
    assert lines[0] == "a,b,c,d,e,f,g" and len(lines) == len(data) + 1
    fields = [line.split(",") for line in lines[1:]]
    assert [[float(x) for x in row] for row in fields] == data
    bad = [(t, v) for row, values in zip(fields, data) for t, v in zip(row, values)
           if not _is_shortest(t, v)]
    assert not bad, bad[:5]
    assert fields[-1][:2] == ["0.003", "0.003"] and fields[-1][5] == "-0.0"


def test_rows_sent_are_kept_when_the_parent_stops_early(tmp_path):
    """The rows of every chunk sent are in the file even when the writer is never closed
    (the parent failed): the child writes until its input ends."""
    writer = CsvWriterProcess(tmp_path / "out.csv", "x\r\n", 1, chunk_rows=10)
    for k in range(25):
        writer.write([float(k)])
    writer._child.stdin.close()  # the parent goes away without close()
    writer._child.wait(timeout=30)
    assert (tmp_path / "out.csv").read_text().splitlines()[1:] == [repr(float(k)) for k in range(20)]


def test_a_file_that_cannot_be_written_is_an_error_with_the_childs_message(tmp_path):
    writer = CsvWriterProcess(tmp_path / "missing" / "out.csv", "x\r\n", 1)
    writer.write([1.0])
    with pytest.raises(OSError, match="out.csv"):
        writer.close()
