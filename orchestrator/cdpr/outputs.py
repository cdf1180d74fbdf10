"""Output folders: each command marks the folder it writes, and refuses one that holds the
results of another command (or files it did not write) unless told to overwrite it.

A command's folder holds ``.cdpr-cosim.json`` (``{"command": "<name>"}``). The same command may
use its own folder again: a command that names what it ``writes`` (``run``, ``export``,
``reproduce``, ``workspace``) replaces its results there, provided the folder holds nothing
else; ``study`` and ``tune`` resume there. What holds one of the command's inputs (its scenario
or FMUs kept in the folder) is never counted as a file of somebody else. A folder is claimed
only once the command's inputs are checked, so that bad input leaves no empty or partial folder
behind.
"""
from __future__ import annotations

import fnmatch
import json
import os
import shutil
from pathlib import Path

from ..core.errors import CosimError

#: The mark a command leaves in its output folder.
MARKER = ".cdpr-cosim.json"


class OutputFolderError(CosimError):
    """An output folder that a command must not write into (exit status 2)."""

    exit_status = 2


def folder_owner(out_dir) -> str | None:
    """The command whose folder ``out_dir`` is, from its mark; None when unmarked."""
    try:
        return json.loads((Path(out_dir) / MARKER).read_text()).get("command")
    except (OSError, ValueError, AttributeError):
        return None


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def claim_output(out_dir, command: str, overwrite: bool = False, inputs=(),
                 writes=None) -> Path:
    """Make ``out_dir`` the output folder of ``command`` (created when missing) and mark it.

    Parameters
    ----------
    out_dir : path
        The folder (``--out``).
    command : str
        The command's name, as in ``cdpr-cosim <command>``.
    overwrite : bool
        ``--overwrite``: a folder of another command, or one holding files the command did not
        write, is emptied first (all of it). Never the current folder or one above it, nor
        a folder that holds one of ``inputs``.
    inputs : sequence of path
        Files (or folders) the command reads (scenario, FMUs), which ``--overwrite`` must not
        delete; an entry of the folder that holds one is not a foreign file.
    writes : sequence of str, or None
        The names (or :mod:`fnmatch` patterns) of the files and folders the command writes into
        its folder: its own folder holding anything else is refused as a folder of another's
        files. None for a command that resumes in its own folder and takes it as it is.

    Raises
    ------
    OutputFolderError
        If the folder holds another command's results or other files, without ``overwrite``,
        or ``overwrite`` would delete what it must not.
    """
    out_dir = Path(out_dir)
    owner, held = _refusal(out_dir, command, overwrite, inputs, writes)
    if held:
        _empty(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if held or owner != command:
        _mark(out_dir, command)
    return out_dir


def check_output(out_dir, command: str, overwrite: bool = False, inputs=(), writes=None) -> None:
    """Raise the :class:`OutputFolderError` that :func:`claim_output` would, touching nothing
    (for a command that checks the folder before a long set-up, such as a cluster)."""
    _refusal(Path(out_dir), command, overwrite, inputs, writes)


def start_over(out_dir, command: str, why: str, inputs=()) -> None:
    """Empty ``out_dir``, a folder of ``command`` already claimed, and mark it again: what
    ``--overwrite`` does to a resumable command's folder that holds another set-up (``why``:
    what it holds, for the error). Never the current folder or one above it, nor a folder
    holding one of ``inputs``.

    Raises
    ------
    OutputFolderError
        If emptying the folder would delete what it must not.
    """
    out_dir = Path(out_dir)
    _check_deletable(out_dir, why, inputs)
    _empty(out_dir)
    _mark(out_dir, command)


def check_start_over(out_dir, why: str, inputs=()) -> None:
    """Raise the :class:`OutputFolderError` that :func:`start_over` would, touching nothing."""
    _check_deletable(Path(out_dir), why, inputs)


def _mark(out_dir: Path, command: str) -> None:
    (out_dir / MARKER).write_text(json.dumps({"command": command}) + "\n")


def _read_paths(inputs) -> list:
    return [Path(os.path.abspath(item)).resolve() for item in inputs if item is not None]


def _refusal(out_dir: Path, command: str, overwrite: bool, inputs, writes) -> tuple:
    """(owner, what the folder holds when it must be emptied first, else "")."""
    owner = folder_owner(out_dir)
    entries = sorted(p.name for p in out_dir.iterdir()) if out_dir.is_dir() else []
    if not entries:
        return owner, ""
    if owner is not None and owner != command:
        held = f"holds the results of 'cdpr-cosim {owner}'"
    else:
        read = _read_paths(inputs)
        foreign = [name for name in entries
                   if not any(_inside(item, (out_dir / name).resolve()) for item in read)
                   and (owner is None or (name != MARKER and writes is not None and not any(
                       fnmatch.fnmatchcase(name, pattern) for pattern in writes)))]
        if not foreign:
            return owner, ""
        held = (f"holds files that 'cdpr-cosim {command}' did not write "
                f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''})")
    if not overwrite:
        raise OutputFolderError(f"--out {out_dir}: {held}; use another --out folder, or "
                                "add --overwrite to empty it first")
    _check_deletable(out_dir, held, inputs)
    return owner, held


def _check_deletable(out_dir: Path, held: str, inputs) -> None:
    """Raise unless ``--overwrite`` may empty ``out_dir`` (``held``: what it holds)."""
    folder = out_dir.resolve()
    if _inside(Path.cwd().resolve(), folder):
        raise OutputFolderError(f"--out {out_dir}: {held}; --overwrite does not empty the "
                                "current folder or a folder above it")
    for item in inputs:
        if item is not None and _inside(Path(os.path.abspath(item)).resolve(), folder):
            raise OutputFolderError(f"--out {out_dir}: {held}; --overwrite would delete "
                                    f"'{item}', which this command reads")


def _empty(out_dir: Path) -> None:
    for entry in out_dir.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
