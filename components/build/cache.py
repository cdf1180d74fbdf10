"""This user's cache folder: the one owner of it (the build's downloads, the study workers' FMUs)."""
from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

logger = logging.getLogger(__name__)


class PrivateCacheError(RuntimeError):
    """A cache folder that is not private to this user (a link, someone else's, or open to
    others): nothing is read from it or written into it."""

    def __init__(self, folder: Path, problems: list[str]):
        self.folder, self.problems = folder, problems
        super().__init__(f"cache folder '{folder}' is not private: {'; '.join(problems)}; it must "
                         "be a folder of yours with mode 700: remove it, or set XDG_CACHE_HOME to "
                         "a folder of your own")


def check_private(folder: Path) -> None:
    """Raise :class:`PrivateCacheError` unless ``folder`` is a real folder (not a link) owned by
    this user that no one else may write to; one that others may only read or enter (a
    ``cdpr-cosim`` made with the default umask by an older version) is made 0700, since no one
    else can have put anything in it (no check on Windows, which has no POSIX owner/mode)."""
    if os.name == "nt":
        return
    info = os.lstat(folder)
    problems = []
    if not stat.S_ISDIR(info.st_mode):
        problems.append("it is not a folder (a symbolic link or a file)")
    if info.st_uid != os.getuid():
        problems.append(f"it is owned by uid {info.st_uid}, not by you (uid {os.getuid()})")
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o022:
        problems.append(f"mode {mode:o} lets others write to it")
    if problems:
        raise PrivateCacheError(folder, problems)
    if mode & 0o077:
        os.chmod(folder, 0o700)
        logger.info("made the cache folder %s private (mode %o -> 700)", folder, mode)


def private_cache(*sub: str) -> Path:
    """This user's cache folder ``$XDG_CACHE_HOME/cdpr-cosim[/sub...]`` (``~/.cache/cdpr-cosim``
    by default), the one owner of it: the build's downloads and the study workers' FMUs.

    ``cdpr-cosim`` and each folder of ``sub`` are created with mode 0700 when missing, and each
    is checked with :func:`check_private`, whoever created it.

    Raises
    ------
    PrivateCacheError
        If one of the folders is not private, naming it, its owner and mode.
    OSError
        If the folder cannot be created (no writable home).
    """
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    Path(base).mkdir(parents=True, exist_ok=True)
    folder = Path(base)
    for name in ("cdpr-cosim", *sub):
        folder = private_folder(folder / name)
    return folder


def private_folder(folder: Path) -> Path:
    """``folder``, created with mode 0700 when missing, and checked with :func:`check_private`
    whoever created it."""
    try:
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    check_private(folder)
    return folder
