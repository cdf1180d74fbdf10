"""The command line: ``python -m components.build`` (and ``cdpr-cosim build``)."""
from __future__ import annotations

import argparse
import sys

from .layout import BuildError
from .package import build_fmus
from .robot import robot_build


def main(argv=None) -> int:
    """Command-line entry: ``python -m components.build [--out DIR] [--robot FILE]
    [--embed-python] [--fmi 2|3|both]``."""
    parser = argparse.ArgumentParser(description="Build the CDPR FMUs (FMI 2.0 and FMI 3.0 "
                                                 "co-simulation).")
    parser.add_argument("--out", default=None,
                        help="output folder (default: fmus/; with --robot, that robot's folder "
                             "under fmus/)")
    parser.add_argument("--robot", default=None, metavar="FILE",
                        help="robot description file the FMUs are built for (default: the "
                             "paper robot)")
    parser.add_argument("--embed-python", action="store_true",
                        help="put a minimal Python runtime into each FMU (runs without Python)")
    parser.add_argument("--fmi", choices=("2", "3", "both"), default="both",
                        help="FMI versions to build (default: both; FMI 3.0 into OUT/fmi3/)")
    args = parser.parse_args(argv)
    from orchestrator.core.errors import CosimError
    try:
        robot, out, notes = robot_build(args.robot, args.out)
        for note in notes:
            sys.stderr.write(f"note: {note}\n")
        built = build_fmus(out, embed_python=args.embed_python, fmi=args.fmi, robot=robot)
    except (BuildError, CosimError) as exc:
        for line in str(exc).splitlines() or [""]:
            sys.stderr.write(f"error: {line}\n")
        return getattr(exc, "exit_status", 1)
    for path in built.values():
        sys.stdout.write(f"{path}\n")
    return 0
