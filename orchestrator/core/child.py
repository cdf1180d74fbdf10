"""The command line of every Python child process the project starts.

A child runs ``python -I -m MODULE``: isolated mode puts neither the current directory nor the
script's folder on ``sys.path`` and ignores the ``PYTHON*`` environment variables and the user's
site-packages, so the child imports the installed project only, whatever the user's current
directory holds (an ``orchestrator/`` or ``components/`` folder there never runs). The
site-packages ``.pth`` files still load under ``-I``, so an editable install (``pip install -e``)
works as a normal one does.
"""
from __future__ import annotations

import sys


def python_module(module: str, *args: str) -> list[str]:
    """The command that runs ``module`` as ``__main__`` in an isolated child of this Python."""
    return [sys.executable, "-I", "-m", module, *map(str, args)]
