"""Reports: ``report.json`` (schema ``dualarm.report/1``), a self-contained ``report.html``,
the PNG panels and the traces (``.npz``), written to a temporary directory and renamed into
place, so that an interrupted run never leaves a half-written report.

Per controller the figure has the paper's six panels (Figs. 2 and 3): (a) stick figures of
the joint configurations, (b) joint torques, (c) internal force, (d) object deformation and
position error, (e) joint velocities, (f) null velocities; Rust solid, MuJoCo dashed, and
beneath each the MuJoCo - Rust difference.
"""

from __future__ import annotations

import base64
import html
import json
import shutil
from pathlib import Path

import numpy as np

from dualarm import trace
from dualarm.checks import suspect_estimate
from dualarm.staging import check_replaceable, commit_stage, new_stage, write_file_atomic

SCHEMA = "dualarm.report/1"

#: Required top-level fields of report.json and their types (checked by :func:`validate_schema`).
SCHEMA_FIELDS = {
    "schema": str,
    "suite": str,
    "created": str,
    "commit": str,
    "versions": dict,
    "machine": dict,
    "tol_scale": float,
    "model": dict,
    "scenarios": list,
    "wall_s": float,
    "summary": dict,
    "checks": list,
    "artifacts": dict,
}
CHECK_FIELDS = {
    "name": str,
    "level": str,
    "value": (float, int, str),
    "budget": (float, int),
    "unit": str,
    "scenario": str,
    "detail": str,
    "kind": str,
    "gate": bool,
    "severity": str,
}


def validate_schema(doc: dict) -> list[str]:
    """Problems of a report document against schema ``dualarm.report/1`` (empty when valid)."""
    problems = []
    for key, typ in SCHEMA_FIELDS.items():
        if key not in doc:
            problems.append(f"missing field {key}")
        elif not isinstance(doc[key], typ):
            problems.append(f"{key}: expected {typ.__name__}, got {type(doc[key]).__name__}")
    if doc.get("schema") != SCHEMA:
        problems.append(f"schema = {doc.get('schema')!r}, expected {SCHEMA!r}")
    for i, c in enumerate(doc.get("checks", [])):
        for key, typ in CHECK_FIELDS.items():
            if key not in c:
                problems.append(f"checks[{i}]: missing {key}")
            elif not isinstance(c[key], typ):
                problems.append(f"checks[{i}].{key}: wrong type {type(c[key]).__name__}")
        if c.get("severity") not in ("pass", "warn", "fail"):
            problems.append(f"checks[{i}].severity = {c.get('severity')!r}")
    s = doc.get("summary", {})
    for key in ("pass", "warn", "fail", "gating_fail"):
        if not isinstance(s.get(key), int):
            problems.append(f"summary.{key}: expected int")
    return problems


# --------------------------------------------------------------------------------------
# plots


def _stick(ax, model, tr, color, ls, times):
    """Stick figures of both arms and the object box at ``times``."""
    obj = model.object
    w, h = obj.size
    for t in times:
        k = int(np.searchsorted(tr["t"], t - 1e-9))
        if k >= len(tr["t"]):
            continue
        o = 0
        for arm in model.arms:
            pts = arm.joint_positions(tr["q"][k, o : o + arm.n])
            ax.plot(pts[:, 0], pts[:, 1], ls, color=color, lw=1.0, marker="o", ms=2)
            o += arm.n
        x, y, th = tr["phi"][k]
        c, s = np.cos(th), np.sin(th)
        corners = np.array(
            [[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2], [-w / 2, -h / 2]]
        )
        rot = corners @ np.array([[c, s], [-s, c]])
        ax.plot(x + rot[:, 0], y + rot[:, 1], ls, color="green", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def controller_figure(model, name: str, rust: dict, mj: dict, variant: str, path: Path) -> None:
    """The six panels for one controller, Rust vs MuJoCo ``variant``, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(rust["t"]), len(mj["t"]))
    t = rust["t"][:n]
    realism = variant == "contact" and "cone_use" in mj and "cone_use" in rust
    rows = 6 if realism else 4
    fig = plt.figure(figsize=(16, 15 if realism else 10), dpi=90)
    gs = fig.add_gridspec(
        rows,
        3,
        height_ratios=[3, 1.2, 3, 1.2] + ([3, 1.2] if realism else []),
        hspace=0.45,
        wspace=0.28,
    )
    fig.suptitle(
        f"{name}: Rust plant (solid) vs MuJoCo {variant} (dashed)"
        + (f" - MuJoCo run stopped: {mj['failure']}" if mj.get("failure") else ""),
        fontsize=12,
    )

    def pair(row, col, key, title, ylabel, cols=None, extra=None, labels=None):
        ax = fig.add_subplot(gs[row, col])
        axd = fig.add_subplot(gs[row + 1, col], sharex=ax)
        a = rust[key][:n] if cols is None else rust[key][:n, cols]
        b = mj[key][:n] if cols is None else mj[key][:n, cols]
        a = a.reshape(n, -1)
        b = b.reshape(n, -1)
        for j in range(a.shape[1]):
            (line,) = ax.plot(t, a[:, j], lw=1.0, label=labels[j] if labels else None)
            ax.plot(t, b[:, j], "--", lw=1.0, color=line.get_color())
            axd.plot(t, b[:, j] - a[:, j], lw=0.8, color=line.get_color())
        if extra:
            extra(ax)
        if labels:
            ax.legend(fontsize=7, ncol=2, loc="best")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        axd.set_ylabel("MuJoCo - Rust", fontsize=8)
        axd.set_xlabel("t [s]")
        axd.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        return ax

    ax = fig.add_subplot(gs[0:2, 0])
    times = np.linspace(0.0, rust["t"][n - 1], 9)
    _stick(ax, model, rust, "tab:blue", "-", times)
    _stick(ax, model, mj, "tab:red", "--", times)
    ax.set_title("(a) joint configurations (every 0.5 s)", fontsize=10)
    joints = [f"arm{i + 1} j{k + 1}" for i, a in enumerate(model.arms) for k in range(a.n)]
    pair(0, 1, "tau", "(b) joint torques", "N m", labels=joints)
    pair(
        0,
        2,
        "V_I",
        "(c) internal force (compression)",
        "N",
        extra=lambda a: a.plot(t, rust["V_Id"][:n, 0], ":", color="k", lw=0.8, label="V_Id"),
    )
    # (d): deformation (penetration, mm) and position error norm (mm)
    for tr in (rust, mj):
        tr["_d_panel"] = np.column_stack(
            [tr["delta"] * 1e3, np.hypot(tr["e"][:, 0], tr["e"][:, 1]) * 1e3]
        )
    pair(
        2,
        0,
        "_d_panel",
        "(d) object deformation and position error",
        "mm",
        labels=["delta_1", "delta_2", "|e_xy|"],
    )
    pair(2, 1, "qd", "(e) joint velocities", "rad/s", labels=joints)
    pair(
        2,
        2,
        "n_dot",
        "(f) null velocities n_dot (n_dot_d dotted)",
        "m^2/s",
        labels=[f"arm{i + 1}" for i in range(rust["n_dot"].shape[1])],
        extra=lambda a: [
            a.plot(t, rust["n_dot_d"][:n, j], ":", color="k", lw=0.8)
            for j in range(rust["n_dot_d"].shape[1])
        ],
    )
    for tr in (rust, mj):
        tr.pop("_d_panel", None)
    if realism:
        # (g) friction-cone use, (h) tangential slip: why the realism check differs
        def spans(ax):
            for ev in mj.get("events", []):
                colour = "orange" if ev["kind"] == "slip" else "grey"
                ax.axvspan(ev["t_start"], ev["t_end"] + 1e-3, color=colour, alpha=0.25, lw=0)

        def cone_extra(ax):
            ax.axhline(1.0, color="k", ls=":", lw=0.8)
            spans(ax)

        for tr in (rust, mj):
            tr["_cone"] = np.clip(tr["cone_use"], 0.0, 2.0)
            tr["_slip"] = tr["slip"] * 1e3
        pair(
            4,
            0,
            "_cone",
            "(g) friction-cone use |f_t| / (mu f_n); Rust: needed",
            "",
            labels=["contact 1", "contact 2"],
            extra=cone_extra,
        )
        pair(
            4,
            1,
            "_slip",
            "(h) tip along the face: rolling + slip (orange: slip)",
            "mm",
            labels=["contact 1", "contact 2"],
            extra=spans,
        )
        for tr in (rust, mj):
            tr.pop("_cone", None)
            tr.pop("_slip", None)
    fig.savefig(path)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# HTML


def _fmt(v) -> str:
    try:
        return f"{float(v):.3e}"
    except (TypeError, ValueError):
        return html.escape(str(v))


def render_html(doc: dict, out_dir: Path) -> str:
    """Self-contained HTML of a report (PNG panels embedded as base64)."""
    order = {"fail": 0, "warn": 1, "pass": 2}
    checks = sorted(doc["checks"], key=lambda c: (not c["gate"], order[c["severity"]]))
    s = doc["summary"]
    colour = {"pass": "#1b7f3b", "warn": "#b8860b", "fail": "#b22222"}
    verdict = "FAIL" if s["gating_fail"] else "PASS"
    rows = []
    for c in checks:
        sev = c["severity"]
        gate = "" if c["gate"] else " (realism, not gating)"
        cmp_ = "&ge;" if c["kind"] == "min" else "&le;"
        rows.append(
            f"<tr><td style='color:{colour[sev]};font-weight:bold'>{sev.upper()}{gate}</td>"
            f"<td>{html.escape(c['level'])}</td><td>{html.escape(c['scenario'])}</td>"
            f"<td>{html.escape(c['name'])}</td><td style='text-align:right'>{_fmt(c['value'])}"
            f"</td><td>{cmp_} {_fmt(c['budget'])} {html.escape(c['unit'])}</td>"
            f"<td>{html.escape(c['detail'])}</td></tr>"
        )
    figs = []
    for png in doc["artifacts"].get("png", []):
        p = out_dir / png
        if p.exists():
            b64 = base64.b64encode(p.read_bytes()).decode()
            figs.append(
                f"<h3>{html.escape(png)}</h3><img style='max-width:100%' "
                f"src='data:image/png;base64,{b64}'/>"
            )
    v = doc["versions"]
    meta = (
        f"suite <b>{html.escape(doc['suite'])}</b>, commit {html.escape(doc['commit'])}, "
        f"created {html.escape(doc['created'])}, {doc['wall_s']:.1f} s wall; "
        + ", ".join(f"{html.escape(k)} {html.escape(str(x))}" for k, x in v.items())
        + f"; machine {html.escape(str(doc['machine'].get('platform')))}; "
        f"tolerance scale {doc['tol_scale']}"
    )
    ev_rows = []
    for run, evs in doc.get("events", {}).items():
        for e in evs[:20]:
            ev_rows.append(
                f"<tr><td>{html.escape(run)}</td><td>{html.escape(e['kind'])}</td>"
                f"<td>{e['contact']}</td><td>{e['t_start']:.3f}</td>"
                f"<td>{e['t_end']:.3f}</td></tr>"
            )
        if len(evs) > 20:
            ev_rows.append(f"<tr><td colspan=5>{html.escape(run)}: {len(evs) - 20} more</td></tr>")
    for run, why in doc.get("failures", {}).items():
        ev_rows.append(
            f"<tr><td>{html.escape(run)}</td><td>stopped</td><td></td>"
            f"<td colspan=2>{html.escape(why)}</td></tr>"
        )
    events = (
        (
            "<h2>Contact events and stopped runs</h2><table><tr><th>run</th><th>event</th>"
            "<th>contact</th><th>from [s]</th><th>to [s]</th></tr>" + "".join(ev_rows) + "</table>"
        )
        if ev_rows
        else ""
    )
    scen = "".join(
        f"<li>{html.escape(x['name'])}: {html.escape(x['file'])} (sha256 {x['sha256'][:12]})</li>"
        for x in doc["scenarios"]
    )
    sus_rows = []
    for g in doc.get("suspects", []):
        for k, sp in enumerate(g["ranked"][:3]):
            expl = f"{sp['explained'] * 100:.1f} %" if "explained" in sp else "read directly"
            sus_rows.append(
                f"<tr><td>{html.escape(g['scenario'])}</td><td>{html.escape(g['level'])}</td>"
                f"<td>{k + 1}</td><td><b>{html.escape(sp['parameter'])}</b></td>"
                f"<td>{html.escape(suspect_estimate(sp))}</td><td>{expl}</td>"
                f"<td>{html.escape(', '.join(g['checks'][:4]))}</td></tr>"
            )
    suspects = (
        "<h2>Suspects: the parameters that best explain the failures</h2>"
        "<table><tr><th>scenario</th><th>level</th><th>rank</th><th>parameter</th>"
        "<th>estimate</th><th>explained</th><th>failing checks</th></tr>"
        + "".join(sus_rows)
        + "</table>"
        if sus_rows
        else ""
    )
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>dualarm report: {html.escape(doc["suite"])}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:1500px}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}
th{{background:#eee}}</style></head><body>
<h1>dualarm validation: <span style="color:{colour["fail" if s["gating_fail"] else "pass"]}">
{verdict}</span></h1>
<p>{s["pass"]} passed, {s["warn"]} warned, {s["fail"]} failed ({s["gating_fail"]} gating).
{meta}</p>
<p>Model {html.escape(doc["model"]["file"])} (sha256 {doc["model"]["sha256"][:12]});
scenarios:</p><ul>{scen}</ul>
{suspects}
<h2>Checks (failures first)</h2>
<table><tr><th>result</th><th>level</th><th>scenario</th><th>check</th><th>value</th>
<th>budget</th><th>what</th></tr>{"".join(rows)}</table>
{events}
<h2>Figures</h2>
<p>Per controller the paper's six panels (Figs. 2, 3): Rust closed-chain plant solid, MuJoCo
dashed, the MuJoCo - Rust difference beneath each panel.</p>
{"".join(figs)}
</body></html>
"""


# --------------------------------------------------------------------------------------
# writing


class ReportWriter:
    """Collects the artifacts of one report in a temporary directory beside ``out_dir`` and
    moves them into place in :meth:`commit` (the old report is replaced only then)."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        check_replaceable(self.out_dir, "report")
        self.tmp = new_stage(self.out_dir)
        self.png: list[str] = []
        self.traces: list[str] = []

    def trace(self, name: str, tr: dict) -> None:
        """Add a trace file ``name.npz``."""
        trace.save_npz(self.tmp / f"{name}.npz", tr)
        self.traces.append(f"{name}.npz")

    def figure(self, model, name: str, rust: dict, mj: dict, variant: str) -> None:
        """Add the six-panel figure of one controller and variant."""
        fname = f"{name}_{variant}.png"
        controller_figure(model, name, rust, mj, variant, self.tmp / fname)
        self.png.append(fname)

    def commit(self, doc: dict) -> Path:
        """Write report.json and report.html, then move the directory into place."""
        doc["artifacts"] = {
            "html": "report.html",
            "json": "report.json",
            "png": self.png,
            "traces": self.traces,
        }
        (self.tmp / "report.json").write_text(json.dumps(doc, indent=2))
        (self.tmp / "report.html").write_text(render_html(doc, self.tmp))
        return commit_stage(self.tmp, self.out_dir, "report")

    def abort(self) -> None:
        """Remove the temporary directory (nothing of the new report remains)."""
        shutil.rmtree(self.tmp, ignore_errors=True)


def rerender(report_dir: Path) -> Path:
    """``dualarm report DIR``: rebuild the PNGs and report.html from report.json + traces."""
    import dualarm

    report_dir = Path(report_dir)
    doc = json.loads((report_dir / "report.json").read_text())
    problems = validate_schema(doc)
    if problems:
        raise ValueError(f"{report_dir / 'report.json'}: not a {SCHEMA} report: {problems[:3]}")
    model = dualarm.load_model(doc["model"]["file"])
    for png in doc["artifacts"]["png"]:
        name, variant = png[: -len(".png")].rsplit("_", 1)
        rust = dict(trace.load(report_dir / f"{name}_rust.npz"))
        mj = dict(trace.load(report_dir / f"{name}_mujoco-{variant}.npz"))
        write_file_atomic(
            report_dir / png,
            lambda p, n=name, r=rust, m=mj, v=variant: controller_figure(model, n, r, m, v, p),
        )
    write_file_atomic(
        report_dir / "report.html", lambda p: p.write_text(render_html(doc, report_dir))
    )
    return report_dir / "report.html"
