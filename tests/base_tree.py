"""The code before N-cable robots (commit b8ea44b), for the tests that compare the paper robot
bit for bit against it: its ``components/`` extracted from the repository's own history
(``git archive``) once per test process, or a checkout named by ``CDPR_BASE_TREE``. None (and
the tests skip, saying why) where neither is there, e.g. in a source archive without history."""
from __future__ import annotations

import functools
import os
import subprocess
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BASE_COMMIT = "b8ea44b"


@functools.lru_cache(maxsize=None)
def base_tree() -> Path | None:
    """A folder whose ``components/`` is that of :data:`BASE_COMMIT`, or None."""
    given = os.environ.get("CDPR_BASE_TREE")
    if given:
        head = subprocess.run(["git", "-C", given, "rev-parse", "HEAD"], capture_output=True,
                              text=True)
        return Path(given) if head.returncode == 0 and head.stdout.startswith(BASE_COMMIT) else None
    folder = Path(tempfile.mkdtemp(prefix="cdpr_base_"))
    archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", BASE_COMMIT,
                              "components"], capture_output=True)
    if archive.returncode != 0:
        return None
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return folder


WHY_NOT = (f"no code of commit {BASE_COMMIT}: the repository has no such history and "
           "CDPR_BASE_TREE names no checkout of it")
