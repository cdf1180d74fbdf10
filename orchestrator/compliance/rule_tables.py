"""The rule registries as Markdown tables: for ``check --list-rules`` and for the docs page.

The static rules (:data:`.static.RULES`) and the dynamic checks and their rules
(:mod:`.exercise_rules`, filled by :mod:`.checks`) each have one owner; their tables in ``docs/compliance.md`` are
written from them by this module, between marker comments, never by hand::

    python -m orchestrator.compliance.rule_tables docs/compliance.md

rewrites every marked block of that page from the registries (a test checks that the page is
current).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

from . import checks as exercise_rules
from .static import RULES as STATIC_RULES

_RULE_HEADER = ("| rule | severity | source | requires |", "|---|---|---|---|")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _rule_rows(rules) -> list[str]:
    rows = [f"| `{r.id}` | {r.severity} | {_cell(r.section)} | {_cell(r.summary)} |"
            for r in rules.values()]
    return [*_RULE_HEADER, *rows]


def static_rules() -> str:
    """The static rules, in the order they run: id, severity, source, what each requires."""
    return "\n".join(_rule_rows(STATIC_RULES))


def exercise_checks() -> str:
    """The dynamic checks: the rules every check applies, then one row per check."""
    every = {v: ", ".join(f"`{r}`" for r in rules)
             for v, rules in exercise_rules.EVERY_CHECK.items()}
    rows = [f"Whatever it does, every check applies {every[2]} to an FMI 2.0 FMU, "
            f"{every[3]} to an FMI 3.0 FMU; besides:", "",
            "| check | FMI | what it does | rules of its findings (besides those of every "
            "check) |", "|---|---|---|---|"]
    for versions in exercise_rules.CHECKS.values():
        for v, c in versions.items():
            rows.append(check_row(c))
    return "\n".join(rows)


def check_row(c) -> str:
    """The table row of one registered check (:class:`.exercise_rules.Check`)."""
    rules = ", ".join(f"`{r}`" for r in c.rules) or "only those of every check"
    return f"| `{c.id}` | {c.fmi}.0 | {_cell(c.summary)} | {rules} |"


def exercise_rules_table() -> str:
    """The rules the dynamic checks' findings rest on."""
    return "\n".join(_rule_rows(exercise_rules.RULES))


#: Block name in the docs page -> its generator.
BLOCKS = {"static-rules": static_rules, "exercise-checks": exercise_checks,
          "exercise-rules": exercise_rules_table}

_TITLES = {"static-rules": "Static rules (cdpr-cosim check)",
           "exercise-checks": "Dynamic checks (cdpr-cosim check --exercise)",
           "exercise-rules": "Rules of the dynamic checks' findings"}


def listing() -> str:
    """What ``cdpr-cosim check --list-rules`` prints: every table, each under a title."""
    return "".join(f"## {_TITLES[name]}\n\n{make()}\n\n" for name, make in BLOCKS.items())


def _block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- BEGIN {name}: [^\n]*-->\n)(.*?)(<!-- END {name} -->)", re.S)


def _content(name: str) -> str:
    """What stands between the markers of block ``name``: its table, set apart by blank lines."""
    return f"\n{BLOCKS[name]()}\n\n"


def stale_blocks(text: str) -> list[str]:
    """Names of the blocks that ``text`` lacks, or whose content is not the registry's."""
    stale = []
    for name in BLOCKS:
        m = _block(name).search(text)
        if m is None or m.group(2) != _content(name):
            stale.append(name)
    return stale


def render(text: str) -> str:
    """``text`` with every marked block rewritten from the registries."""
    for name in BLOCKS:
        text = _block(name).sub(lambda m, name=name: f"{m.group(1)}{_content(name)}{m.group(3)}",
                                text)
    return text


def main(argv=None) -> int:
    """Rewrite the marked blocks of each page named on the command line."""
    for page in argv if argv is not None else sys.argv[1:]:
        path = Path(page)
        text = path.read_text(encoding="utf-8")
        missing = [n for n in BLOCKS if _block(n).search(text) is None]
        if missing:
            print(f"error: {page}: no marked block {', '.join(missing)}", file=sys.stderr)
            return 1
        path.write_text(render(text), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
