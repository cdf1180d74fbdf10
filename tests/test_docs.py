"""The documentation holds together: README.md, docs/ and fmus/README.md.

Every relative link and anchor resolves inside the repository, every repository file named in
backticks exists, nothing outside the repository is cited, and every ``cdpr-cosim`` command
shown parses with the real argument parser (its subcommand and options exist; a command
without placeholders is parsed in full).
"""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from orchestrator.cdpr.cli import _glue_negative_values, build_parser

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted([REPO / "README.md", REPO / "fmus" / "README.md", *(REPO / "docs").glob("*.md")])

FENCE = re.compile(r"^(```|~~~)[^\n]*\n.*?^\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"(`+)(.+?)\1", re.S)
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6})[ \t]+(.+?)(?:[ \t]+#+)?[ \t]*$", re.M)
#: Top-level folders of the repository: a backticked path starting with one is a file of ours.
TOP = ("components", "orchestrator", "tests", "benchmarks", "scenarios", "docs", "fmus")
REPO_PATH = re.compile(rf"^(?:{'|'.join(TOP)})/[\w./-]*$")
#: What the build writes under fmus/ (not committed; only fmus/README.md is ours): a page may
#: name such a file, which a fresh clone has only once the FMUs are built.
BUILD_OUTPUT = re.compile(r"^fmus/(?!README\.md$).+")


def _rel(page: Path) -> str:
    return str(page.relative_to(REPO))


def _prose(text: str) -> str:
    """The text without fenced code blocks and inline code spans."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = INLINE_CODE.sub(lambda m: m.group(2), heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)  # a link keeps its text
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """Every anchor of the page's headings, with GitHub's -1, -2 suffixes for repeats."""
    seen: dict[str, int] = {}
    out = set()
    for _level, heading in HEADING.findall(FENCE.sub("", page.read_text(encoding="utf-8"))):
        s = slug(heading)
        n = seen.get(s, 0)
        out.add(s if n == 0 else f"{s}-{n}")
        seen[s] = n + 1
    return out


def links():
    for page in PAGES:
        for target in LINK.findall(_prose(page.read_text(encoding="utf-8"))):
            yield page, target


def test_the_slugs_are_githubs():
    assert slug("Dynamic checks: `--exercise`") == "dynamic-checks---exercise"
    assert slug("The compliance checker: `cdpr-cosim check`") == \
        "the-compliance-checker-cdpr-cosim-check"
    assert slug("Beyond the paper: winch feed-forward") == "beyond-the-paper-winch-feed-forward"


def test_the_link_finder_sees_links_and_skips_code():
    text = "a [b](c.md#d) `[e](f.md)` ![g](h.png)\n```\n[i](j.md)\n```\n"
    assert LINK.findall(_prose(text)) == ["c.md#d", "h.png"]


def test_there_are_pages_and_links():
    assert len(PAGES) >= 12
    assert sum(1 for _ in links()) > 50


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_relative_link_and_anchor_resolves(page):
    problems = []
    for target in LINK.findall(_prose(page.read_text(encoding="utf-8"))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if REPO not in dest.parents and dest != REPO:
            problems.append(f"{target}: outside the repository")
        elif not dest.exists():
            problems.append(f"{target}: no such file")
        elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
            problems.append(f"{target}: no heading with anchor #{anchor} in {_rel(dest)}")
    assert problems == [], f"{_rel(page)}: " + "; ".join(problems)


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_repository_file_named_in_backticks_exists(page):
    text = page.read_text(encoding="utf-8")
    named = {m.group(2) for m in INLINE_CODE.finditer(FENCE.sub("", text))}
    missing = sorted(p for p in named if REPO_PATH.match(p) and not BUILD_OUTPUT.match(p)
                     and not (REPO / p).exists())
    assert missing == [], f"{_rel(page)} names files that do not exist: {missing}"


def test_nothing_outside_the_repository_is_cited():
    cited = ("../shared", "shared/design-notes", "design-notes.md", "design notes")
    sources = [*PAGES, *REPO.glob("components/**/*.py"), *REPO.glob("orchestrator/**/*.py"),
               *REPO.glob("benchmarks/**/*.py"), *REPO.glob("tests/**/*.py"),
               *REPO.glob("scenarios/**/*.toml")]
    found = [f"{_rel(p)}: {c}" for p in sources if p != Path(__file__).resolve()
             for c in cited if c in p.read_text(encoding="utf-8")]
    assert found == []


# --- the cdpr-cosim commands shown ------------------------------------------------------
def _code_lines(text: str):
    """Lines of code: each fenced block's lines (continuations joined), and each inline span."""
    for block in FENCE.finditer(text):
        command = None
        for line in block.group(0).splitlines()[1:-1]:
            line = re.sub(r"(^|\s)#.*$", "", line)  # a comment
            stripped = line.strip()
            if command is not None and line[:1].isspace() and stripped[:1] in "[-":
                command += " " + stripped  # a continuation of the command above
                continue
            if command is not None:
                yield command
            command = stripped or None
        if command is not None:
            yield command
    for span in INLINE_CODE.finditer(FENCE.sub("", text)):
        yield span.group(2)


def commands(text: str) -> list[str]:
    """Every ``cdpr-cosim ...`` command in the text's code, comments and shell chains cut off."""
    out = []
    for line in _code_lines(text):
        line = line.removeprefix("$ ")
        for part in re.split(r"&&|;", line):
            part = part.strip()
            if part.startswith("cdpr-cosim ") or part == "cdpr-cosim":
                out.append(part)
    return out


_SUBPARSERS = next(a for a in build_parser()._actions if a.dest == "command").choices
_GLOBAL = set(build_parser()._option_string_actions)
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z_]*(\.\.\.)?$|^[A-Z]+\.[a-z]+(\.\.\.)?$")


def problems_of(command: str) -> list[str]:
    """What is wrong with a command shown: an unknown subcommand or option, or, for a command
    with arguments and no placeholders, whatever the parser refuses. ``cdpr-cosim`` alone or
    with a subcommand alone names the command in prose."""
    tokens = _glue_negative_values(shlex.split(command)[1:])  # as main() reads them
    if not tokens:
        return []
    words = [t for t in tokens if not t.startswith("-") and t.strip("[]")]
    sub = next((w for w in words if not w.startswith("[")), None)
    if sub is None and all(t in _GLOBAL for t in tokens):  # cdpr-cosim --version
        return []
    if sub not in _SUBPARSERS:
        return [f"unknown subcommand {sub!r}"]
    known = _GLOBAL | set(_SUBPARSERS[sub]._option_string_actions)
    bad = [o for o in (t.strip("[]").split("=")[0] for t in tokens if t.strip("[").startswith("-"))
           if o not in known]
    if bad:
        return [f"{sub}: unknown option {', '.join(bad)}"]
    metasyntax = any(c in command for c in "[]|<>…") or "..." in command
    if metasyntax or any(_PLACEHOLDER.match(t) for t in tokens) or tokens == [sub]:
        return []
    try:
        build_parser().parse_args(tokens)
    except SystemExit:
        return [f"does not parse: {tokens}"]
    return []


def test_the_command_checker_finds_what_is_wrong():
    assert problems_of("cdpr-cosim check --list-rules") == []
    assert problems_of("cdpr-cosim") == [] and problems_of("cdpr-cosim export") == []
    assert problems_of("cdpr-cosim chek x.fmu") == ["unknown subcommand 'chek'"]
    assert problems_of("cdpr-cosim --version") == []
    assert problems_of("cdpr-cosim --versio") == ["unknown subcommand None"]
    assert problems_of("cdpr-cosim run S.toml --out DIR [--fast]") == ["run: unknown option --fast"]
    assert problems_of("cdpr-cosim reproduce --out results") == []
    assert problems_of("cdpr-cosim tune s.toml --out d --cost mse") != []  # not a choice
    assert commands("`a && cdpr-cosim build --out x`\n```\ncdpr-cosim run s.toml  # c\n"
                    "   [--quiet]\n```\n") == ["cdpr-cosim run s.toml [--quiet]",
                                             "cdpr-cosim build --out x"]


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_cdpr_cosim_command_shown_parses(page):
    shown = commands(page.read_text(encoding="utf-8"))
    problems = [f"{c!r}: {p}" for c in shown for p in problems_of(c)]
    assert problems == [], f"{_rel(page)}: " + "; ".join(problems)


def test_the_pages_show_every_subcommand():
    shown = {shlex.split(c)[1] for page in PAGES for c in commands(page.read_text())
             if len(shlex.split(c)) > 1}
    assert set(_SUBPARSERS) <= shown
