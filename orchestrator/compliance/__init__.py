"""Compliance checks of any FMI 2.0 or FMI 3.0 FMU, each finding an error, a warning or a recommendation.

``check_fmu(path)`` runs fmpy's validator and this package's static rules
(:mod:`.static`); :mod:`.report` writes the findings as text, JSON or JUnit XML.
"""
from __future__ import annotations

import re
from pathlib import Path

from .findings import ERROR, RECOMMENDATION, SEVERITIES, WARNING, Finding, Rule, counts, failing
from .model import ArchiveError, open_fmu, parse_model
from .static import ARCHIVE_RULES, MODEL_RULES, RULES
from .static3 import FMI3_RULES, parse as parse_fmi3

__all__ = ["check_fmu", "check_fmus", "Finding", "Rule", "RULES", "ERROR", "WARNING",
           "RECOMMENDATION", "SEVERITIES", "counts", "failing"]

#: fmpy message pattern -> rule id. Messages of a rule that :mod:`.static` checks itself are
#: dropped (the static rule reports the same problem); the others are kept under the id.
_FMPY_RULES = (
    (re.compile(r"^(ERROR|WARNING|FATAL|ERR) \(line \d+, column \d+\)"), "fmi2.schema"),
    (re.compile(r"contains a backslash"), "fmi2.zip-paths"),
    (re.compile(r"not a legal variable name|contains an illegal .* character"),
     "fmi2.variable-name"),
    (re.compile(r"variable name .* is not unique"), "fmi2.name-unique"),
    (re.compile(r'must have variability != "continuous"'), "fmi2.variability-type"),
    (re.compile(r"has no start value"), "fmi2.start-required"),
    (re.compile(r"combination (of )?causality"), "fmi2.causality-variability"),
    (re.compile(r"but provides a start value"), "fmi2.start-forbidden"),
    (re.compile(r"unit .* is not defined"), "fmi2.unit-declared"),
    (re.compile(r"declaredType"), "fmi2.declared-type"),
    (re.compile(r"dependenciesKind|dependencies and dependenciesKind"), "fmi2.dependencies"),
    (re.compile(r"ModelStructure/Outputs"), "fmi2.outputs"),
    (re.compile(r"derivative attribute|must have the attribute \"derivative\""),
     "fmi2.derivatives"),
    (re.compile(r"InitialUnknowns"), "fmi2.initial-unknowns"),
)
_OWN = {rule_id for rule_id, _fn in MODEL_RULES + ARCHIVE_RULES} | {"fmi2.zip-paths"}


#: fmpy message pattern -> rule id for FMI 3.0 (the same principle as :data:`_FMPY_RULES`).
_FMPY_RULES_3 = (
    (re.compile(r"^(ERROR|WARNING|FATAL|ERR) \(line \d+, column \d+\)"), "fmi3.schema"),
    (re.compile(r"contains a backslash"), "fmi2.zip-paths"),
    (re.compile(r"unit .* is not defined|declaredType"), "fmi3.unit-declared"),
    (re.compile(r"(Output|InitialUnknown|ContinuousStateDerivative)"), "fmi3.outputs"),
    (re.compile(r"independent"), "fmi3.independent"),
    (re.compile(r"valueReference"), "fmi3.vr-unique"),
    (re.compile(r"variable name .* is not unique"), "fmi3.name-unique"),
    (re.compile(r"combination (of )?causality|initial"), "fmi3.causality-variability"),
    (re.compile(r"start value"), "fmi3.start"),
)
_OWN_3 = {rule_id for rule_id, _fn in FMI3_RULES} | {"fmi2.zip-paths"}


def _fmpy_findings(path: Path, label: str, fmi: int = 2) -> list[Finding]:
    """fmpy's ``validate_fmu`` messages that no static rule covers, as findings."""
    from fmpy.validation import validate_fmu
    patterns, own = (_FMPY_RULES_3, _OWN_3) if fmi == 3 else (_FMPY_RULES, _OWN)
    out = []
    for message in validate_fmu(str(path)):
        rule_id = next((r for pattern, r in patterns if pattern.search(message)),
                       "fmpy.validation")
        if rule_id in own:
            continue
        r = RULES[rule_id]
        out.append(Finding(label, r.severity, r.id, r.section, f"fmpy: {message}"))
    return out


def _run(rules, md, label) -> list[Finding]:
    out = []
    for rule_id, fn in rules:
        r = RULES[rule_id]
        try:
            for message, variable in fn(md):
                out.append(Finding(label, r.severity, r.id, r.section, message, variable))
        except Exception as exc:  # a description too broken for this rule: say so, go on
            out.append(Finding(label, ERROR, r.id, r.section,
                               f"could not be checked ({type(exc).__name__}: {exc})"))
    return out


def _entry_findings(problems, rule_id: str, label: str) -> list[Finding]:
    """One finding of ``rule_id`` per archive entry problem (see :mod:`orchestrator.core.archive`)."""
    r = RULES[rule_id]
    return [Finding(label, r.severity, r.id, r.section, f"archive {p}") for p in problems]


def check_fmu(path) -> list[Finding]:
    """Every finding of one FMU: errors, warnings and recommendations.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file. A missing file, a folder, a non-ZIP or truncated file or an
        unreadable model description gives one ``fmi2.archive`` error, never an exception;
        each archive entry that must not be extracted (an absolute path, ``..``, a symbolic
        link, ...) one ``fmi2.zip-paths`` error, each entry that cannot be read back one
        ``fmi2.archive-integrity`` error.

    Returns
    -------
    list of Finding
        Empty when the FMU is clean; each finding's ``fmu`` is the file name.
    """
    path = Path(path)
    label = path.name
    archive = RULES["fmi2.archive"]
    try:
        md = open_fmu(path)
    except ArchiveError as exc:
        return [Finding(label, ERROR, archive.id, archive.section, f"{label}: {exc}"),
                *_entry_findings(exc.unsafe, "fmi2.zip-paths", label)]
    entries = (_entry_findings(md.unsafe, "fmi2.zip-paths", label)
               + _entry_findings(md.damaged, "fmi2.archive-integrity", label))
    version = md.root.get("fmiVersion")
    if md.root.tag == "fmiModelDescription" and (version or "").startswith("3."):
        return _sorted(_check_fmi3(md, path, label, entries))
    if md.root.tag != "fmiModelDescription" or version != "2.0":
        r = RULES["fmi2.version"]
        return [Finding(label, ERROR, r.id, r.section,
                        f"fmiVersion=\"{version}\": not an FMI 2.0 or 3.0 model description"),
                *entries]
    findings = entries + _fmpy_findings(path, label)
    schema_valid = not any(f.rule == "fmi2.schema" for f in findings)
    try:
        parse_model(md)
    except Exception as exc:  # values the schema would reject: the schema finding says why
        if schema_valid:
            findings.append(Finding(label, ERROR, archive.id, archive.section,
                                    f"modelDescription.xml cannot be interpreted: {exc}"))
        return findings
    if schema_valid:
        findings += _run(MODEL_RULES, md, label)
    findings += _run(ARCHIVE_RULES, md, label)
    # fmpy's reader can fail on what a static rule reported (e.g. an index out of range);
    # keep its generic message only when nothing else explains it.
    if any(f.severity == ERROR and not f.rule.startswith("fmpy.") for f in findings):
        findings = [f for f in findings if f.rule != "fmpy.validation"]
    return _sorted(findings)


def _sorted(findings) -> list[Finding]:
    order = {s: k for k, s in enumerate(SEVERITIES)}
    rank = {rule_id: k for k, rule_id in enumerate(RULES)}
    return sorted(findings, key=lambda f: (order[f.severity], rank.get(f.rule, 0)))


def _check_fmi3(md, path: Path, label: str, entries) -> list[Finding]:
    """The findings of an FMI 3.0 FMU: fmpy's validator, then :mod:`.static3`'s rules (those
    on the model's content only on a schema-valid description)."""
    findings = entries + _fmpy_findings(path, label, fmi=3)
    model = parse_fmi3(md)
    schema_valid = not any(f.rule == "fmi3.schema" for f in findings)
    findings += _run([(r, fn) for r, fn in FMI3_RULES
                      if schema_valid or r in ("fmi3.model-identifier", "fmi3.binary-symbols")],
                     model, label)
    if any(f.severity == ERROR and not f.rule.startswith("fmpy.") for f in findings):
        findings = [f for f in findings if f.rule != "fmpy.validation"]
    return findings


def check_fmus(paths) -> dict[str, list[Finding]]:
    """:func:`check_fmu` of each path, keyed by the path as given (in order)."""
    return {str(p): check_fmu(p) for p in paths}
