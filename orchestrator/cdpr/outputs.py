"""Output folders: each command marks the folder it writes, and refuses one that holds the
results of another command (or files it did not write) unless told to overwrite it.

A command's folder holds ``.cdpr-cosim.json`` (``{"command": "<name>"}``). The same command may
use its own folder again (``run`` replaces its results there; ``study`` and ``tune`` resume
there). A folder is claimed only once the command's inputs are checked, so that bad input
leaves no empty or partial folder behind.
"""
from __future__ import annotations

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


def claim_output(out_dir, command: str, overwrite: bool = False, inputs=()) -> Path:
    """Make ``out_dir`` the output folder of ``command`` (created when missing) and mark it.

    Parameters
    ----------
    out_dir : path
        The folder (``--out``).
    command : str
        The command's name, as in ``cdpr-cosim <command>``.
    overwrite : bool
        ``--overwrite``: a folder of another command, or one holding files no command of
        ours wrote, is emptied first (all of it). Never the current folder or one above it, nor
        a folder that holds one of ``inputs``.
    inputs : sequence of path
        Files the command reads (scenario, FMUs), which ``--overwrite`` must not delete.

    Raises
    ------
    OutputFolderError
        If the folder holds another command's results or other files, without ``overwrite``,
        or ``overwrite`` would delete what it must not.
    """
    out_dir = Path(out_dir)
    owner, held = _refusal(out_dir, command, overwrite, inputs)
    if held:
        _empty(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if owner != command:
        (out_dir / MARKER).write_text(json.dumps({"command": command}) + "\n")
    return out_dir


def check_output(out_dir, command: str, overwrite: bool = False, inputs=()) -> None:
    """Raise the :class:`OutputFolderError` that :func:`claim_output` would, touching nothing
    (for a command that checks the folder before a long set-up, such as a cluster)."""
    _refusal(Path(out_dir), command, overwrite, inputs)


def _refusal(out_dir: Path, command: str, overwrite: bool, inputs) -> tuple:
    """(owner, what the folder holds when it must be emptied first, else "")."""
    owner = folder_owner(out_dir)
    entries = sorted(p.name for p in out_dir.iterdir()) if out_dir.is_dir() else []
    if not entries or owner == command:
        return owner, ""
    held = (f"holds the results of 'cdpr-cosim {owner}'" if owner else
            f"holds files that 'cdpr-cosim {command}' did not write "
            f"({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''})")
    if not overwrite:
        raise OutputFolderError(f"--out {out_dir}: {held}; use another --out folder, or "
                                "add --overwrite to empty it first")
    folder = out_dir.resolve()
    if _inside(Path.cwd().resolve(), folder):
        raise OutputFolderError(f"--out {out_dir}: {held}; --overwrite does not empty the "
                                "current folder or a folder above it")
    for item in inputs:
        if item is not None and _inside(Path(os.path.abspath(item)).resolve(), folder):
            raise OutputFolderError(f"--out {out_dir}: {held}; --overwrite would delete "
                                    f"'{item}', which this command reads")
    return owner, held


def _empty(out_dir: Path) -> None:
    for entry in out_dir.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
