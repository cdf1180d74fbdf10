"""Findings as text (grouped by FMU and severity), JSON, or JUnit XML (a test case per FMU and rule)."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from .findings import ERROR, SEVERITIES, WARNING, counts, failing
from .static import MODEL_RULES, RULES

_PLURAL = {"error": "errors", "warning": "warnings", "recommendation": "recommendations"}


def count_line(findings, severities=SEVERITIES) -> str:
    """``"1 error, 0 warnings, 3 recommendations"`` (of the ``severities`` given)."""
    c = counts(findings)
    return ", ".join(f"{c[s]} {s if c[s] == 1 else _PLURAL[s]}" for s in severities)


def passed(results, strict: bool = False) -> bool:
    """True when no FMU has a failing finding (errors; any finding when ``strict``)."""
    return not any(failing(f, strict) for f in results.values())


def text(results: dict, strict: bool = False) -> str:
    """The findings for a terminal: per FMU a count line, then its findings by severity.

    Parameters
    ----------
    results : dict
        FMU path -> list of :class:`~.findings.Finding`, as from ``check_fmus``.
    strict : bool
        Whether warnings and recommendations fail the check (said in the last line).
    """
    lines = []
    for fmu, findings in results.items():
        lines.append(f"{fmu}: {count_line(findings)}")
        for severity in SEVERITIES:
            mine = [f for f in findings if f.severity == severity]
            if mine:
                lines.append(f"  {_PLURAL[severity]}:")
                lines += [f"    [{f.rule}] {f.message} ({f.section})" for f in mine]
    every = [f for findings in results.values() for f in findings]
    n = len(results)
    if not every:
        lines.append(f"no problem found in {n} FMU(s)")
    else:
        verdict = "passed" if passed(results, strict) else "failed"
        mode = " (strict: warnings and recommendations fail too)" if strict else ""
        lines.append(f"{verdict}: {n} FMU(s), {count_line(every)}{mode}")
    return "\n".join(lines) + "\n"


def _exercise_counts(checks) -> str:
    """``"9 passed, 0 failed, 1 skipped; 0 errors, 2 warnings"`` of a list of check results."""
    from .exercise import FAIL, PASS, SKIP
    n = {o: sum(r.outcome == o for r in checks) for o in (PASS, FAIL, SKIP)}
    findings = [f for r in checks for f in r.findings]
    return (f"{n[PASS]} passed, {n[FAIL]} failed, {n[SKIP]} skipped; "
            f"{count_line(findings, (ERROR, WARNING))}")


def exercise_text(exercised: dict, strict: bool = False) -> str:
    """The dynamic checks for a terminal: per FMU each check's outcome and its findings, each
    with its severity, rule, source and reproducer (the FMI calls, one a line, with their
    statuses). A check fails on an error; a check that passed may show warnings."""
    lines = []
    for fmu, checks in exercised.items():
        lines.append(f"{fmu}: exercise: {_exercise_counts(checks)}")
        for r in checks:
            note = f" ({r.note})" if r.note else ""
            lines.append(f"  {r.outcome.upper():4} {r.check}{note}")
            for f in r.findings:
                lines.append(f"       {f.severity} [{f.rule}]: {f.message} ({f.section})")
                if f.reproducer:
                    lines.append("       reproducer:")
                    lines += [f"         {line}" for line in f.reproducer.splitlines()]
    verdict = "passed" if exercise_passed(exercised, strict) else "failed"
    mode = " (strict: warnings fail too)" if strict else ""
    every = [r for checks in exercised.values() for r in checks]
    lines.append(f"exercise {verdict}: {len(exercised)} FMU(s), checks "
                 f"{_exercise_counts(every)}{mode}")
    return "\n".join(lines) + "\n"


def exercise_passed(exercised, strict: bool = False) -> bool:
    """True when no dynamic check has an error (and, when ``strict``, none has a warning)."""
    return not any(failing(r.findings, strict)
                   for checks in (exercised or {}).values() for r in checks)


def to_json(results: dict, strict: bool = False, exercised: dict | None = None) -> str:
    """The findings as a JSON document: per FMU its counts and findings, plus the rules;
    with ``exercised`` (from ``--exercise``) also per FMU each dynamic check's outcome."""
    doc = {
        "strict": strict,
        "passed": passed(results, strict) and exercise_passed(exercised, strict),
        "fmus": [{"fmu": fmu, "passed": not failing(findings, strict), "counts": counts(findings),
                  "findings": [f.to_dict() for f in findings]}
                 for fmu, findings in results.items()],
        "rules": {r.id: {"severity": r.severity, "section": r.section, "summary": r.summary}
                  for r in RULES.values()},
    }
    if exercised is not None:
        from .checks import CHECKS, RULES as EXERCISE_RULES, rules_of
        doc["exercise"] = [{"fmu": fmu, "passed": exercise_passed({fmu: checks}, strict),
                            "counts": counts(f for r in checks for f in r.findings),
                            "checks": [r.to_dict() for r in checks]}
                           for fmu, checks in exercised.items()]
        doc["exercise_checks"] = {
            cid: {f"fmi{v}": {"summary": c.summary, "rules": list(rules_of(cid, v))}
                  for v, c in versions.items()}
            for cid, versions in CHECKS.items()}
        doc["exercise_rules"] = {r.id: {"severity": r.severity, "section": r.section,
                                        "summary": r.summary}
                                 for r in EXERCISE_RULES.values()}
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def _skipped_rules(findings) -> tuple[set, str]:
    """Rules not run on an FMU, and why: it could not be opened, or its schema is invalid."""
    rules = {f.rule for f in findings}
    if rules & {"fmi2.archive", "fmi2.version"}:
        return set(RULES) - rules, "not checked: the FMU could not be read as an FMI 2.0 FMU"
    if "fmi2.schema" in rules:
        return {r for r, _fn in MODEL_RULES}, "not checked: the model description is schema-invalid"
    return set(), ""


def _exercise_cases(suite, fmu, checks, strict) -> tuple[int, int, int]:
    """A ``testcase`` per dynamic check, failed by an error (any finding when ``strict``),
    the ``failure``'s ``type`` the severity of its first; (tests, failures, skipped) added."""
    n_fail = n_skip = 0
    for r in checks:
        case = ET.SubElement(suite, "testcase", classname=Path(fmu).stem, name=r.check)
        bad = failing(r.findings, strict)  # errors first
        if bad:
            n_fail += 1
            head = bad[0].message if len(bad) == 1 else f"{len(bad)} findings: {bad[0].message}"
            failure = ET.SubElement(case, "failure", type=bad[0].severity, message=head)
            failure.text = "\n\n".join(
                f"{f.severity} [{f.rule}]: {f.message} ({f.section})"
                + (f"\nreproducer:\n{f.reproducer}" if f.reproducer else "") for f in bad)
        elif r.outcome == "skip":
            n_skip += 1
            ET.SubElement(case, "skipped", message=r.note)
        others = [f for f in r.findings if f not in bad]
        if others:
            ET.SubElement(case, "system-out").text = "\n".join(
                f"{f.severity} [{f.rule}]: {f.message} ({f.section})" for f in others)
    return len(checks), n_fail, n_skip


def junit(results: dict, strict: bool = False, exercised: dict | None = None) -> bytes:
    """The findings as JUnit XML: ``testsuites/testsuite`` per FMU, ``testcase`` per rule.

    A rule's test case fails (``failure``, its ``type`` the severity) when the rule has a
    finding that fails the check; findings that do not fail it go to ``system-out``. With
    ``exercised`` (``--exercise``) each FMU's suite also has a ``testcase`` per dynamic check
    (``name`` its id, e.g. ``exercise.reset``), the reproducer in the failure's text.
    """
    suites = ET.Element("testsuites", name="cdpr-cosim check")
    total = total_failures = total_skipped = 0
    exercised = exercised or {}
    for fmu, findings in results.items():
        name = Path(fmu).name
        skipped, why = _skipped_rules(findings)
        suite = ET.SubElement(suites, "testsuite", name=name)
        n_fail = n_skip = 0
        for r in RULES.values():
            case = ET.SubElement(suite, "testcase", classname=Path(fmu).stem, name=r.id)
            mine = [f for f in findings if f.rule == r.id]
            bad = failing(mine, strict)
            if bad:
                n_fail += 1
                head = bad[0].message if len(bad) == 1 else f"{len(bad)} findings: {bad[0].message}"
                failure = ET.SubElement(case, "failure", type=bad[0].severity, message=head)
                failure.text = "\n".join(f"{f.severity}: {f.message} ({f.section})" for f in bad)
            elif r.id in skipped:
                n_skip += 1
                ET.SubElement(case, "skipped", message=why)
            others = [f for f in mine if f not in bad]
            if others:
                ET.SubElement(case, "system-out").text = "\n".join(
                    f"{f.severity}: {f.message} ({f.section})" for f in others)
        n = len(RULES)
        if fmu in exercised:
            n_ex, f_ex, s_ex = _exercise_cases(suite, fmu, exercised[fmu], strict)
            n, n_fail, n_skip = n + n_ex, n_fail + f_ex, n_skip + s_ex
        suite.set("tests", str(n))
        suite.set("failures", str(n_fail))
        suite.set("errors", "0")
        suite.set("skipped", str(n_skip))
        total, total_failures, total_skipped = (total + n, total_failures + n_fail,
                                                total_skipped + n_skip)
    suites.set("tests", str(total))
    suites.set("failures", str(total_failures))
    suites.set("errors", "0")
    suites.set("skipped", str(total_skipped))
    ET.indent(suites)
    return ET.tostring(suites, encoding="utf-8", xml_declaration=True) + b"\n"


def has_errors(results) -> bool:
    """True when any FMU has an error-severity finding."""
    return any(f.severity == ERROR for findings in results.values() for f in findings)
