"""What reading and checking a project file takes, shared by every kind (scenario, study,
calibration, robot): one TOML reader, one way to check a table, the checks of single values.

Every problem of a file is collected and reported at once (:class:`Problems`, raised as a
:class:`ScenarioError` or one of its kinds), one line each, naming the file, the key and what
is allowed.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Callable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

from ..core.errors import CosimError


class ScenarioError(CosimError):
    """A scenario file is malformed.

    Attributes
    ----------
    problems : list of str
        Every problem found, each naming the file, the key and what is allowed.
    exit_status : int
        The command's exit status: 2, bad input (nothing ran), as for a bad option.
    """

    exit_status = 2

    def __init__(self, *problems: str):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))




def read_toml(path: Path, kind: str, error: type[Exception]) -> dict:
    """The table of a TOML file; ``error`` names the file when it cannot be read or parsed.

    ``kind`` names the file in the message ("scenario", "study").
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read the {kind} file: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise error(f"{path}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; a "
                    f"{kind} file is TOML, which is UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None




def read_checked(path, build: Callable, kind: str, problems: "Problems"):
    """``build(data, problems, source, base_dir)`` of the TOML file ``path``, its folder the
    base of the paths in it; None (the reason in ``problems``) when it cannot be read."""
    path = Path(path)
    try:
        data = read_toml(path, kind, problems.error)
    except ScenarioError as exc:
        problems.extend(exc.problems)
        return None
    return build(data, problems, source=str(path), base_dir=path.parent)



# --- checking values -----------------------------------------------------------------------
class BadValue(ValueError):
    """A value a key does not take; the message says what was given and what is allowed.

    Attributes
    ----------
    lines : list of str
        The problems, one line each: several when several items of a list are bad (the
        message joins them), else the message alone.
    """

    def __init__(self, message: str, lines=()):
        super().__init__(message)
        self.lines = list(lines) or [message]


def got(value) -> str:
    return f"{type(value).__name__} {value!r}"


def number(value) -> float:
    """A finite number (an integer is taken as a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadValue(f"expected a number, got {got(value)}")
    if not math.isfinite(value):
        raise BadValue(f"expected a finite number, got {value!r}")
    return float(value)


def whole(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadValue(f"expected a whole number, got {got(value)}")
    return value


def text(value) -> str:
    if not isinstance(value, str):
        raise BadValue(f"expected a string, got {got(value)}")
    return value


def flag(value) -> bool:
    if not isinstance(value, bool):
        raise BadValue(f"expected true or false, got {got(value)}")
    return value




def scalar(value):
    """A parameter value: a finite number, a boolean or a string."""
    if isinstance(value, bool) or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return number(value)
    raise BadValue(f"expected a number, boolean or string, got {got(value)}")


def one_of(*allowed: str) -> Callable:
    """A check that takes one of the strings ``allowed``."""
    def check(value) -> str:
        if value not in allowed:
            raise BadValue(f"{value!r} is not allowed; allowed values: {', '.join(allowed)}")
        return value
    return check


def positive(check: Callable, unit: str = "") -> Callable:
    """``check``, and the value must be > 0."""
    def checked(value):
        out = check(value)
        if not out > 0:
            raise BadValue(f"{value!r}{' ' + unit if unit else ''} is not allowed; it must be > 0")
        return out
    return checked


class Problems:
    """The problems found in one file, each ``file: where: what``."""

    def __init__(self, source: str, error: type[ScenarioError] = ScenarioError):
        self.source, self.error, self.lines = source, error, []

    def add(self, where: str, message: str) -> None:
        self.lines.append(f"{self.source}: {where}: {message}")

    def extend(self, lines) -> None:
        """Add problems that already name their file (``file: where: what``)."""
        self.lines.extend(lines)

    def raise_if_any(self) -> None:
        if self.lines:
            raise self.error(*self.lines)


class Table:
    """One TOML table of a file, read key by key.

    Opening it notes a value that is not a table and every unknown key (``keys`` None: any
    key is allowed). Each :meth:`read` checks one value and notes what is wrong with it.

    Parameters
    ----------
    problems : Problems
        Where the problems go.
    name : str
        The table in messages, e.g. ``[simulation]`` or ``[[vary]] 2``.
    data : object
        The parsed value of the table.
    keys : iterable of str or None
        The keys the table may have.
    """

    def __init__(self, problems: Problems, name: str, data, keys=None):
        self.problems, self.name, self.bad = problems, name, set()
        if not isinstance(data, dict):
            problems.add(name, f"must be a table, got {type(data).__name__}")
            data = {}
        self.data = data
        if keys is not None:
            keys = tuple(keys)
            for key in data:
                if key not in keys:
                    problems.add(name, f"unknown key '{key}'; allowed keys: {', '.join(sorted(keys))}")

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def read(self, key: str, check: Callable, default=None):
        """The checked value of ``key``; ``default`` when it is absent or bad (then noted)."""
        if key not in self.data:
            return default
        try:
            return check(self.data[key])
        except BadValue as exc:
            for line in exc.lines:  # one line per problem
                self.fail(key, line)
            return default

    def fail(self, key: str | None, message: str) -> None:
        """Note a problem with ``key`` (None: with the table itself)."""
        self.problems.add(self.name if key is None else f"{self.name} {key}", message)
        self.bad.add(key)

    def ok(self, *keys: str) -> bool:
        """No problem was noted with any of ``keys``."""
        return not self.bad.intersection(keys)

    def sub(self, key: str, keys=None) -> "Table":
        """The sub-table ``[name.key]`` (``[key]`` at the top level)."""
        name = f"[{key}]" if self.name == "top level" else f"[{self.name.strip('[]')}.{key}]"
        return Table(self.problems, name, self.data.get(key, {}), keys)


def in_unit_interval(value) -> float:
    """A number in (0, 1]."""
    out = number(value)
    if not 0.0 < out <= 1.0:
        raise BadValue(f"{value!r} is not allowed; it must be in (0, 1]")
    return out


def at_least(low: float, unit: str = "") -> Callable:
    """A check that takes a finite number >= ``low``."""
    def check(value) -> float:
        out = number(value)
        if out < low:
            raise BadValue(f"{value!r}{' ' + unit if unit else ''} is not allowed; it must be "
                           f">= {low:g}")
        return out
    return check


def whole_at_least_zero(value) -> int:
    out = whole(value)
    if out < 0:
        raise BadValue(f"{value!r} is not allowed; it must be >= 0")
    return out

