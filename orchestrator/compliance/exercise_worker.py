"""One dynamic check of ``cdpr-cosim check --exercise``, run in a process of its own.

``python -I -m orchestrator.compliance.exercise_worker CONFIG.json`` (isolated: the installed
project only, whatever the current folder holds) loads the FMU's binary, runs the check of the
registry (:mod:`.exercise_rules`, filled by :mod:`.checks`) named in the config for the FMU's
FMI version on a session of :mod:`.exercise_session`, and writes its outcome as JSON to the
config's ``result`` file; the trace of every call goes to the ``trace`` file. A check the
registry does not have for that version is reported as not exercised.
"""
from __future__ import annotations

import json
import sys

from .checks import find
from .exercise_session import Session, Session3, Skip


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cfg = json.loads(open(argv[0], encoding="utf-8").read())
    fmi = cfg.get("fmi", 2)
    result = {"skipped": None, "findings": []}
    found = find(f"exercise.{cfg['check']}", fmi)
    if found is None:
        result["skipped"] = f"not exercised for FMI {fmi}.0"
        with open(cfg["result"], "w", encoding="utf-8") as f:
            json.dump(result, f)
        return 0
    session = Session3(cfg) if fmi == 3 else Session(cfg)
    try:
        found.run(session)
    except Skip as skip:
        result["skipped"] = str(skip)
    result["findings"] = session.findings
    session.trace.close()
    with open(cfg["result"], "w", encoding="utf-8") as f:
        json.dump(result, f)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
