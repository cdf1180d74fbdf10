"""What an FMU's ZIP archive may hold before anything of it is extracted: the one owner of that rule.

FMI 2.0 §2.3 fixes the layout of an FMU's archive: ``modelDescription.xml`` at its root and
the folders ``binaries``, ``sources``, ``resources``, ``documentation`` beside it, every path
relative to the archive's root with ``/`` as separator. An entry that is an absolute path,
starts with a drive letter, climbs out with ``..``, separates with a backslash (a folder
separator on Windows) or is a symbolic link would make an extractor write or point outside
the folder it extracts into. ``cdpr-cosim check`` reports each such entry
(:mod:`orchestrator.compliance`) and the master refuses the FMU (:func:`verify`, called by
:class:`~orchestrator.core.slave.FmuFile` before it extracts and by
:meth:`~orchestrator.core.execution.Execution.check`).
"""
from __future__ import annotations

import re
import stat
import zipfile
import zlib
from pathlib import Path
from typing import NamedTuple

from .errors import CosimError

#: Where the rule comes from.
SECTION = "FMI 2.0 §2.3"
#: One line: what the rule requires of every entry.
SUMMARY = ("every archive entry is a relative path inside the FMU with '/' as separator: no "
           "leading '/', drive letter or ':', backslash, '..' component or symbolic link")
#: One line: what the integrity rule requires.
INTEGRITY_SUMMARY = "every archive entry can be read: its data decompresses and matches its CRC"

_DRIVE = re.compile(r"^[A-Za-z]:")
#: Errors that reading a damaged or truncated archive raises (zipfile, zlib, the file system).
READ_ERRORS = (OSError, EOFError, zipfile.BadZipFile, zlib.error, RuntimeError, ValueError)


class EntryProblem(NamedTuple):
    """An archive entry that breaks the rule.

    Attributes
    ----------
    entry : str
        The entry's name as stored in the archive.
    problem : str
        What is wrong with it, e.g. ``"is an absolute path"``.
    """

    entry: str
    problem: str

    def __str__(self):
        return f"entry '{self.entry}' {self.problem}"


class ArchiveRefused(CosimError):
    """An FMU that is not extracted: its archive cannot be read or holds an unsafe entry.

    Attributes
    ----------
    path : str
        The FMU file.
    problems : list of EntryProblem
        Every unsafe or damaged entry (empty when the archive cannot be opened at all).
    detail : str
        The message without the FMU's name.
    exit_status : int
        2: an FMU the user gave is bad input; nothing of it ran.
    """

    exit_status = 2

    def __init__(self, path, detail: str, problems=()):
        self.path, self.detail, self.problems = str(path), detail, list(problems)
        super().__init__(f"FMU '{self.path}' refused: {detail}")


def entry_problem(info: zipfile.ZipInfo) -> str | None:
    """What makes one entry unsafe to extract (several reasons joined), or None if it is fine."""
    name = info.filename
    why = []
    if name.startswith(("/", "\\")):
        why.append("is an absolute path")
    if _DRIVE.match(name):
        why.append("starts with a drive letter")
    elif ":" in name:
        why.append("holds a ':' (a drive or a Windows stream name)")
    if "\\" in name:
        why.append("uses a backslash, a folder separator on Windows ('/' is the separator)")
    if ".." in re.split(r"[/\\]", name):
        why.append("has a '..' component, which leads out of the FMU's folder")
    if stat.S_ISLNK(info.external_attr >> 16):
        why.append("is a symbolic link")
    return " and ".join(why) or None


def unsafe_entries(infos) -> list[EntryProblem]:
    """Every entry of ``infos`` (a ZipFile's ``infolist()``) that breaks the rule, in order."""
    return [EntryProblem(i.filename, p) for i in infos if (p := entry_problem(i)) is not None]


def damaged_entries(archive: zipfile.ZipFile) -> list[EntryProblem]:
    """Every entry whose data cannot be read back (decompression or CRC error), in order."""
    out = []
    for info in archive.infolist():
        if info.is_dir():
            continue
        try:
            with archive.open(info) as f:
                while f.read(1 << 20):
                    pass
        except READ_ERRORS as exc:
            out.append(EntryProblem(info.filename, f"cannot be read ({exc})"))
    return out


def _listed(problems) -> str:
    shown = "; ".join(map(str, problems[:3]))
    more = f"; and {len(problems) - 3} more" if len(problems) > 3 else ""
    return shown + more


def verify(path) -> None:
    """Refuse an FMU whose archive cannot be read whole or holds an unsafe entry.

    Reads the whole archive once and extracts nothing.

    Raises
    ------
    ArchiveRefused
        One line naming the FMU and its unsafe or damaged entries (at most three shown).
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            unsafe = unsafe_entries(archive.infolist())
            if unsafe:
                raise ArchiveRefused(path, f"its archive's {_listed(unsafe)} ({SECTION}: only "
                                           f"relative paths inside the FMU, '/' as separator, "
                                           f"no links)", unsafe)
            broken = damaged_entries(archive)
    except READ_ERRORS as exc:
        raise ArchiveRefused(path, f"not a readable ZIP archive ({exc})") from None
    if broken:
        raise ArchiveRefused(path, f"its archive is damaged: {_listed(broken)}", broken)
