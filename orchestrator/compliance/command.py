"""The ``cdpr-cosim check`` subcommand: its arguments and what it does with them.

Kept apart from ``orchestrator.cdpr.cli`` so that further check modes add their options and
findings here.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import check_fmus
from . import report

DESCRIPTION = ("Check FMUs against the FMI 2.0 or FMI 3.0 standard. Every finding is an error (the "
               "standard is violated), a warning (allowed, but likely to break importers) or a "
               "recommendation (this project's house rules: units, descriptions). Exit 1 on "
               "errors; with --strict also on warnings and recommendations. With --exercise "
               "the FMUs are also run through dynamic checks, each in its own process, whose "
               "findings are errors (the standard is violated) or warnings (robustness).")


def _checks(text: str) -> list[str]:
    from .exercise import NAMES
    names = [c.strip().removeprefix("exercise.") for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in NAMES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown check {', '.join(unknown) or '(none)'}; the checks: {', '.join(NAMES)}")
    return names


def _positive(kind):
    def parse(text):
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{text}: must be positive")
        return value
    return parse


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``check`` options to its subparser."""
    p.add_argument("fmu", nargs="*", help="FMU files (at least one, unless --list-rules)")
    p.add_argument("--list-rules", action="store_true",
                   help="print the tables of the static rules, the dynamic checks and their "
                        "rules (Markdown, as in docs/compliance.md) and exit")
    p.set_defaults(usage_error=p.error)
    p.add_argument("--strict", action="store_true",
                   help="fail on warnings and recommendations too, not only on errors")
    p.add_argument("--json", action="store_true",
                   help="print the findings as JSON instead of text")
    p.add_argument("--junit", metavar="FILE", help="also write the findings as JUnit XML to FILE")
    g = p.add_argument_group("dynamic checks (--exercise)")
    g.add_argument("--exercise", action="store_true",
                   help="also run each FMU's binary through the dynamic checks (life cycle, "
                        "reset, FMU state, bad values and value references, illegal call "
                        "orders, random call sequences), each in its own process")
    g.add_argument("--timeout", metavar="SECONDS", type=_positive(float), default=30.0,
                   help="time one check may take before it counts as hung (default: 30)")
    g.add_argument("--seed", type=int, default=0,
                   help="seed of the random call sequences and garbage bytes (default: 0)")
    g.add_argument("--sequences", metavar="N", type=_positive(int), default=20,
                   help="number of random call sequences (default: 20)")
    g.add_argument("--steps", metavar="N", type=_positive(int), default=5,
                   help="fmi2DoStep calls per run in the comparisons (default: 5)")
    g.add_argument("--checks", metavar="LIST", type=_checks, default=None,
                   help="comma-separated checks to run (default: all)")
    g.add_argument("--quiet", action="store_true",
                   help="no progress display (on standard error) while the checks run")
    # Every option of the group but --exercise applies to the dynamic checks only: its default
    # is None, to tell an option given from one left out (run() puts the defaults back).
    only_exercise = {a.dest: a.default for a in g._group_actions if a.dest != "exercise"}
    p.set_defaults(exercise_only=only_exercise, **dict.fromkeys(only_exercise))


def _exercise_options(args) -> None:
    """Refuse the options of the dynamic checks without --exercise (they would be ignored: say
    so rather than check less); put back the defaults of those left out."""
    given = [f"--{dest.replace('_', '-')}" for dest in args.exercise_only
             if getattr(args, dest) is not None]
    if given and not args.exercise:
        args.usage_error(f"{', '.join(given)}: {'it applies' if len(given) == 1 else 'they apply'} "
                         "only to the dynamic checks; add --exercise")
    for dest, default in args.exercise_only.items():
        if getattr(args, dest) is None:
            setattr(args, dest, default)


def run(args) -> int:
    """Check every FMU named in ``args``, report, and return the exit status (0 or 1)."""
    if args.list_rules:
        from .rule_tables import listing
        sys.stdout.write(listing())
        return 0
    if not args.fmu:
        args.usage_error("the following arguments are required: fmu (or --list-rules)")
    _exercise_options(args)
    results = check_fmus(args.fmu)
    exercised = None
    if args.exercise:
        from .exercise import exercise_fmus
        exercised = exercise_fmus(args.fmu, timeout=args.timeout, seed=args.seed,
                                  sequences=args.sequences, steps=args.steps, checks=args.checks,
                                  progress=not args.quiet)
    if args.junit:
        Path(args.junit).write_bytes(report.junit(results, args.strict, exercised))
    if args.json:
        out = report.to_json(results, args.strict, exercised)
    else:
        out = report.text(results, args.strict)
        if exercised is not None:
            out += report.exercise_text(exercised, args.strict)
    sys.stdout.write(out)
    ok = report.passed(results, args.strict) and report.exercise_passed(exercised, args.strict)
    return 0 if ok else 1
