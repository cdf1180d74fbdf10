"""The study workers' FMU cache is private and every file is checked when used (issue 27, item 3)."""
from __future__ import annotations

import hashlib
import logging
import os
import stat

import pytest

from orchestrator.core.errors import CosimError
from orchestrator.cdpr.study.engine import local_fmu
from orchestrator.cdpr.study.plan import FmuRef

BLOB = b"PK\x03\x04 the bytes of an FMU"


@pytest.fixture
def cache_home(tmp_path, monkeypatch):
    """The user's cache directory (XDG_CACHE_HOME) in a fresh folder, and the ref of BLOB."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache", FmuRef(digest=hashlib.sha256(BLOB).hexdigest(), filename="Tiny.fmu")


def test_the_cache_is_created_private_under_the_users_cache_directory(cache_home):
    home, ref = cache_home
    path = local_fmu(ref, BLOB)
    assert path.startswith(str(home) + os.sep)
    with open(path, "rb") as f:
        assert f.read() == BLOB
    folder = home / "cdpr-cosim" / "fmus"
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700 and folder.stat().st_uid == os.getuid()


@pytest.mark.parametrize("mode", [0o777, 0o755, 0o770])
def test_a_cache_folder_others_can_use_is_refused(cache_home, mode):
    home, ref = cache_home
    folder = home / "cdpr-cosim" / "fmus"
    folder.mkdir(parents=True)
    folder.chmod(mode)
    with pytest.raises(CosimError, match=f"FMU cache folder '{folder}' is not private") as err:
        local_fmu(ref, BLOB)
    assert f"mode {mode:o}" in str(err.value) and not any(folder.iterdir())


@pytest.mark.skipif(os.getuid() != 0, reason="giving a folder to another user needs root")
def test_a_cache_folder_of_another_user_is_refused(cache_home):
    home, ref = cache_home
    folder = home / "cdpr-cosim" / "fmus"
    folder.mkdir(parents=True, mode=0o700)
    os.chown(folder, 12345, -1)
    with pytest.raises(CosimError, match="owned by uid 12345"):
        local_fmu(ref, BLOB)


def test_a_cache_file_swapped_after_its_first_use_is_not_used(cache_home, caplog):
    home, ref = cache_home
    path = local_fmu(ref, BLOB)
    with open(path, "r+b") as f:  # another process changes the file in place
        f.write(b"EVIL")
    with caplog.at_level(logging.WARNING, logger="orchestrator.cdpr.study.engine"):
        again = local_fmu(ref, BLOB)
    with open(again, "rb") as f:
        assert hashlib.sha256(f.read()).hexdigest() == ref.digest
    assert any("changed since it was written" in r.getMessage() and path in r.getMessage()
               for r in caplog.records)


def test_damaged_bytes_are_refused(cache_home):
    _, ref = cache_home
    with pytest.raises(CosimError, match="arrived damaged"):
        local_fmu(ref, BLOB + b"x")
