"""CI outputs of ``dualarm validate``: JUnit XML (``--junit FILE``) and a Markdown summary
(``--summary-md FILE``, e.g. ``$GITHUB_STEP_SUMMARY``), both from ``report.json`` so that they
say what the console and the HTML say (:func:`dualarm.gate.checks.summary`).

JUnit: one ``<testsuite>`` per scenario, one ``<testcase>`` per check (``classname`` the
scenario and level, ``name`` the check). A failing gating check is a ``<failure>`` with its
value, budget and unit; a warning passes with the numbers in ``<system-out>``; a realism
check beyond budget passes (it never gates) and says so in ``<system-out>``. The file is
written atomically and only ever replaces a JUnit file that dualarm wrote.

Markdown: appended (``$GITHUB_STEP_SUMMARY`` is appended to by every step): the verdict line,
the gating failures and warnings with values and budgets, the suspects, the report's path.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from dualarm.errors import ValidationError
from dualarm.gate.checks import summary_line, suspect_estimate, unit_text
from dualarm.outputs.staging import check_writable, named, write_file_atomic

#: The ``name`` of the root element of the JUnit files dualarm writes (what makes one ours).
JUNIT_ROOT = "dualarm"


def _value(c: dict[str, Any]) -> str:
    try:
        return f"{float(c['value']):.3e}"
    except (TypeError, ValueError):
        return str(c["value"])


def _cmp(c: dict[str, Any]) -> str:
    return ">=" if c["kind"] == "min" else "<="


def describe(c: dict[str, Any]) -> str:
    """A check as one line: ``value <= budget unit (detail)``."""
    unit = unit_text(c["unit"])
    return f"{_value(c)} {_cmp(c)} {float(c['budget']):.3e}{unit} ({c['detail']})"


def check_junit_target(path: Path) -> None:
    """Refuse (:class:`ValidationError`) a JUnit path that holds a file dualarm did not
    write, before any work."""
    path = Path(path)
    check_writable(path)
    if path.exists():
        try:
            ours = ET.parse(path).getroot().get("name") == JUNIT_ROOT
        except (ET.ParseError, OSError):
            ours = False
        if not ours:
            raise ValidationError(
                f"{path}: exists and is not a dualarm JUnit file; refusing to replace it"
            )


def junit_tree(doc: dict[str, Any]) -> ET.ElementTree:
    """The JUnit XML of a report document."""
    s = doc["summary"]
    root = ET.Element(
        "testsuites",
        name=JUNIT_ROOT,
        tests=str(len(doc["checks"])),
        failures=str(s["gate"]["fail"]),
        skipped=str(sum(c["severity"] == "na" for c in doc["checks"])),
        time=f"{doc['wall_s']:.3f}",
    )
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for c in doc["checks"]:
        by_scenario.setdefault(c["scenario"] or doc["suite"], []).append(c)
    for scen, checks in by_scenario.items():
        fails = sum(c["gate"] and c["severity"] == "fail" for c in checks)
        skipped = sum(c["severity"] == "na" for c in checks)
        suite = ET.SubElement(
            root,
            "testsuite",
            name=scen,
            tests=str(len(checks)),
            failures=str(fails),
            skipped=str(skipped),
        )
        for c in checks:
            case = ET.SubElement(
                suite, "testcase", classname=f"{scen}.{c['level']}", name=c["name"]
            )
            if c["gate"] and c["severity"] == "fail":
                f = ET.SubElement(case, "failure", message=describe(c), type="budget")
                sp = c.get("suspects") or []
                f.text = describe(c) + (
                    f"\nsuspect: {sp[0]['parameter']}: {suspect_estimate(sp[0])}" if sp else ""
                )
            elif c["severity"] == "na":
                ET.SubElement(case, "skipped", message=f"not applicable: {c.get('na', '')}")
            elif c["severity"] != "pass":
                what = "warning" if c["gate"] else "realism (not gating), beyond budget"
                ET.SubElement(case, "system-out").text = f"{what}: {describe(c)}"
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(doc: dict[str, Any], path: Path) -> None:
    """Write the JUnit XML of ``doc`` to ``path`` atomically."""
    tree = junit_tree(doc)
    write_file_atomic(Path(path), lambda p: tree.write(p, encoding="utf-8", xml_declaration=True))


def check_markdown_target(path: Path) -> None:
    """Refuse a Markdown path that cannot be appended to, before any work (a full disk, as
    ``/dev/full``, shows only when written: then the error names the path)."""
    check_writable(Path(path), append=True)


def markdown(doc: dict[str, Any], report_dir: Path | None = None) -> str:
    """The Markdown summary of a report document."""
    s = doc["summary"]
    icon = "❌" if s["verdict"] == "fail" else "✅"
    lines = [f"## {icon} dualarm validate {doc['suite']}: {summary_line(s)}", ""]
    bad = [c for c in doc["checks"] if c["severity"] in ("warn", "fail") and c["gate"]]
    bad.sort(key=lambda c: c["severity"] != "fail")
    if bad:
        lines += ["| result | scenario | check | value | budget |", "|---|---|---|---|---|"]
        for c in bad:
            unit = unit_text(c["unit"])
            lines.append(
                f"| {c['severity'].upper()} | {c['scenario']} | {c['name']} | {_value(c)} | "
                f"{_cmp(c)} {float(c['budget']):.3e}{unit} |"
            )
        lines.append("")
    for g in doc.get("suspects", []):
        top = g["ranked"][0]
        lines.append(
            f"- suspect ({g['scenario']}, {g['level']}): **{top['parameter']}**: "
            f"{suspect_estimate(top)}"
        )
    realism = s["realism"]
    if sum(realism.values()):
        lines.append(
            f"- realism checks (contact variant, never gating): {realism['fail']} beyond budget"
        )
    if report_dir is not None:
        lines.append(f"- report: `{Path(report_dir) / 'report.html'}`")
    return "\n".join(lines) + "\n"


def append_markdown(doc: dict[str, Any], path: Path, report_dir: Path | None = None) -> None:
    """Append the Markdown summary to ``path`` (created if absent; existing text is kept),
    in one write."""
    text = markdown(doc, report_dir).encode()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            while text:
                text = text[os.write(fd, text) :]
        finally:
            os.close(fd)
    except OSError as e:
        raise named(e, path) from None
