"""Reports: ``report.json`` (schema ``dualarm.report/2``), a self-contained ``report.html``,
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
from collections.abc import Callable, Iterable, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from dualarm.gate.checks import summary_line, suspect_estimate, unit_text
from dualarm.outputs import trace
from dualarm.outputs.output_schemas import REPORT_ID as SCHEMA  # noqa: E402
from dualarm.outputs.staging import check_replaceable, commit_stage, new_stage, write_file_atomic

if TYPE_CHECKING:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from dualarm._core import Model


def validate_schema(doc: dict[str, Any]) -> list[str]:
    """Problems of a report document against its JSON Schema
    (:data:`dualarm.outputs.output_schemas.REPORT`, ``dualarm.report/2``); empty when
    valid."""
    from dualarm.outputs.output_schemas import REPORT, conforms

    return conforms(doc, REPORT)


# --------------------------------------------------------------------------------------
# plots


def _stick(
    ax: Any, model: Model, tr: dict[str, Any], cmap: str, ls: str, times: np.ndarray, label: bool
) -> None:
    """Stick figures of both arms and the object box at ``times``, coloured light (start) to
    dark (end) by ``cmap``; the first and last are labelled with their time."""
    import matplotlib

    obj = model.object
    w, h = obj.size
    colours = matplotlib.colormaps[cmap](np.linspace(0.35, 1.0, len(times)))
    for j, t in enumerate(times):
        k = int(np.searchsorted(tr["t"], t - 1e-9))
        if k >= len(tr["t"]):
            continue
        o = 0
        for arm in model.arms:
            pts = arm.joint_positions(tr["q"][k, o : o + arm.n])
            ax.plot(pts[:, 0], pts[:, 1], ls, color=colours[j], lw=1.0, marker="o", ms=2)
            o += arm.n
        x, y, th = tr["phi"][k]
        c, s = np.cos(th), np.sin(th)
        corners = np.array(
            [[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2], [-w / 2, -h / 2]]
        )
        rot = corners @ np.array([[c, s], [-s, c]])
        ax.plot(x + rot[:, 0], y + rot[:, 1], ls, color=colours[j], lw=0.8)
        if j in (0, len(times) - 1) and label:
            ax.annotate(f"t = {tr['t'][k]:.1f} s", (x, y + h), fontsize=7, ha="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _events(tr: dict[str, Any]) -> list[tuple[str, float, float]]:
    """(kind, t_start, t_end) of a trace's contact events and of its early stop."""
    out = [(e["kind"], e["t_start"], e["t_end"]) for e in tr.get("events", [])]
    if tr.get("failure") and len(tr["t"]):
        out.append(("stopped", float(tr["t"][-1]), float(tr["t"][-1])))
    return out


EVENT_STYLE = {"slip": ("orange", "slip"), "separation": ("grey", "separation")}


def mark_events(ax: Any, events: Iterable[tuple[str, float, float]]) -> None:
    """Shade slip (orange) and separation (grey) spans, and draw the early stop (red line)."""
    for kind, t0, t1 in events:
        if kind == "stopped":
            ax.axvline(t0, color="red", lw=1.0, ls="-")
        else:
            ax.axvspan(t0, t1 + 1e-3, color=EVENT_STYLE.get(kind, ("grey",))[0], alpha=0.25, lw=0)


def no_rows(name: str, rust: dict[str, Any], mj: dict[str, Any], variant: str, path: Path) -> None:
    """The figure (PNG or GIF, by ``path``'s suffix) of a run in which a plant completed no
    control period (e.g. the controller failed at its first step): what each plant said."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    lines = [f"{name}: Rust plant vs MuJoCo {variant}: nothing to plot"]
    for plant, tr in (("Rust", rust), (f"MuJoCo {variant}", mj)):
        why = tr.get("failure") or "ran through"
        lines.append(f"{plant}: {len(tr['t'])} control periods; {why}")
    fig = plt.figure(figsize=(9, 1.6), dpi=90)
    import textwrap

    text = "\n".join(textwrap.fill(line, 110) for line in lines)
    fig.text(0.01, 0.5, text, fontsize=9, va="center", family="monospace")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    buf.seek(0)
    with Image.open(buf) as im:
        im.save(path, format="GIF" if Path(path).suffix.lower() == ".gif" else "PNG")


def controller_figure(
    model: Model, name: str, rust: dict[str, Any], mj: dict[str, Any], variant: str, path: Path
) -> None:
    """The six panels for one controller, Rust vs MuJoCo ``variant``, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(rust["t"]), len(mj["t"]))
    if n == 0:
        return no_rows(name, rust, mj, variant, path)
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
        f"{name}: Rust plant vs MuJoCo {variant}"
        + (f" - MuJoCo run stopped: {mj['failure']}" if mj.get("failure") else ""),
        fontsize=12,
    )
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Line2D([], [], color="k", ls="-", label="Rust closed-chain plant"),
        Line2D([], [], color="k", ls="--", label=f"MuJoCo {variant}"),
        Line2D([], [], color="k", ls=":", label="setpoint"),
        Patch(color="orange", alpha=0.4, label="slip (MuJoCo)"),
        Patch(color="grey", alpha=0.4, label="separation (MuJoCo)"),
        Line2D([], [], color="red", ls="-", label="run stopped"),
    ]
    fig.legend(handles=handles, loc="upper right", ncol=3, fontsize=8, frameon=False)
    events = _events(mj) + _events(rust)

    def pair(
        row: int,
        col: int,
        key: str,
        title: str,
        ylabel: str,
        cols: Any = None,
        extra: Callable[[Any], object] | None = None,
        labels: Sequence[str] | None = None,
    ) -> Any:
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
        mark_events(ax, events)
        mark_events(axd, events)
        if labels:
            ax.legend(fontsize=7, ncol=2, loc="best")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(f"[{ylabel}]" if ylabel else "[1]")
        axd.set_ylabel(f"MuJoCo - Rust [{ylabel or '1'}]", fontsize=8)
        axd.set_xlabel("t [s]")
        axd.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        return ax

    ax = fig.add_subplot(gs[0:2, 0])
    times = np.linspace(0.0, rust["t"][n - 1], 9)
    _stick(ax, model, rust, "Blues", "-", times, True)
    _stick(ax, model, mj, "Reds", "--", times, False)
    ax.set_title(
        f"(a) configurations every {times[1] - times[0]:.2f} s, light to dark in time\n"
        "(Rust blue solid, MuJoCo red dashed)",
        fontsize=9,
    )
    joints = [f"arm{i + 1} j{k + 1}" for i, a in enumerate(model.arms) for k in range(a.n)]
    pair(0, 1, "tau", "(b) joint torques", "N m", labels=joints)
    vid = np.asarray(rust["V_Id"][:n]).reshape(n, -1)
    if model.object.n_internal > 1:  # every component against its own setpoint

        def setpoints(a: Any) -> None:
            for c in range(vid.shape[1]):
                a.plot(t, vid[:, c], ":", color="k", lw=0.8)

        rigid = model.object.rigid
        pair(
            0,
            2,
            "V_I",
            "(c) internal force: "
            + (
                "compression, shear (N), bending (N m)"
                if rigid and len(model.arms) == 2
                else "the linkage's components (N" + (", N m)" if rigid else ")")
            ),
            "N, N m" if rigid else "N",
            extra=setpoints,
            labels=model.object.internal_names,
        )
    else:
        pair(
            0,
            2,
            "V_I",
            "(c) internal force (compression)",
            "N",
            extra=lambda a: a.plot(t, vid[:, 0], ":", color="k", lw=0.8, label="V_Id"),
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
        labels=[f"delta_{i + 1}" for i in range(len(model.arms))] + ["|e_xy|"],
    )
    pair(2, 1, "qd", "(e) joint velocities", "rad/s", labels=joints)
    pair(
        2,
        2,
        "n_dot",
        "(f) null velocities n_dot (n_dot_d dotted)",
        "rad/s",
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
        def cone_extra(ax: Any) -> None:
            ax.axhline(1.0, color="k", ls=":", lw=0.8)

        for tr in (rust, mj):
            tr["_cone"] = np.clip(tr["cone_use"], 0.0, 2.0)
            tr["_slip"] = tr["slip"] * 1e3
        pair(
            4,
            0,
            "_cone",
            "(g) friction-cone use |f_t| / (mu f_n); Rust: needed",
            "1",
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
        )
        for tr in (rust, mj):
            tr.pop("_cone", None)
            tr.pop("_slip", None)
    fig.savefig(path)
    plt.close(fig)


#: Frames per second of the animations, and seconds of motion per frame (real time x 1).
ANIMATION_FPS = 10


def animation_gif(
    model: Model, name: str, rust: dict[str, Any], mj: dict[str, Any], variant: str, path: Path
) -> None:
    """An animated GIF of one run: both arms and the object, Rust (blue, solid) and MuJoCo
    (red, dashed) overlaid, real time at :data:`ANIMATION_FPS` frames per second, with the
    time, ``V_I`` of both plants and any contact event or early stop in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if min(len(rust["t"]), len(mj["t"])) == 0:
        return no_rows(name, rust, mj, variant, path)
    n = max(len(rust["t"]), len(mj["t"]))
    dt = float(rust["t"][1] - rust["t"][0]) if len(rust["t"]) > 1 else 1e-3
    stride = max(1, int(round(1.0 / (ANIMATION_FPS * dt))))
    frames = list(range(0, n, stride))
    obj = model.object
    w, h = obj.size
    corners = np.array(
        [[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2], [-w / 2, -h / 2]]
    )
    fig, ax = plt.subplots(figsize=(4.2, 3.6), dpi=64)
    pts = [arm.joint_positions(rust["q"][0, : arm.n]) for arm in model.arms]
    allx = np.concatenate([np.array(a.base)[:1] for a in model.arms])
    reach = max(sum(a.lengths) for a in model.arms)
    ax.set_xlim(allx.min() - 0.1 * reach, allx.max() + 0.1 * reach)
    low = min([0.0] + [a.base[1] for a in model.arms])
    ax.set_ylim(low - 0.15 * reach, 1.05 * reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    lines = {}
    for key, colour, ls in (("rust", "tab:blue", "-"), ("mj", "tab:red", "--")):
        lines[key] = [ax.plot([], [], ls, color=colour, lw=1.4, marker="o", ms=3)[0] for _ in pts]
        lines[key].append(ax.plot([], [], ls, color=colour, lw=1.0)[0])
    lines["rust"][0].set_label("Rust")
    lines["mj"][0].set_label(f"MuJoCo {variant}")
    ax.legend(fontsize=7, loc="lower center", ncol=2)
    title = ax.set_title("", fontsize=8)
    events = _events(mj)

    def draw(k: int) -> list[Any]:
        for key, tr in (("rust", rust), ("mj", mj)):
            kk = min(k, len(tr["t"]) - 1)
            o = 0
            for i, arm in enumerate(model.arms):
                p = arm.joint_positions(tr["q"][kk, o : o + arm.n])
                lines[key][i].set_data(p[:, 0], p[:, 1])
                o += arm.n
            x, y, th = tr["phi"][kk]
            c, s = np.cos(th), np.sin(th)
            r = corners @ np.array([[c, s], [-s, c]])
            lines[key][-1].set_data(x + r[:, 0], y + r[:, 1])
        tk = rust["t"][min(k, len(rust["t"]) - 1)]
        now = [
            e[0] for e in events if e[1] <= tk <= e[2] + 1e-3 or (e[0] == "stopped" and tk >= e[1])
        ]
        vi = (
            f"V_I {rust['V_I'][min(k, len(rust['t']) - 1), 0]:.2f} / "
            f"{mj['V_I'][min(k, len(mj['t']) - 1), 0]:.2f} N"
        )
        title.set_text(f"{name}  t = {tk:.1f} s  {vi}" + (f"  [{', '.join(now)}]" if now else ""))
        return [*lines["rust"], *lines["mj"], title]

    # Blitting by hand: the axes, ticks and legend are drawn once; each frame restores that
    # background and draws only the moving artists (10x faster than FuncAnimation's redraws).
    from PIL import Image

    fig.tight_layout()
    moving = [*lines["rust"], *lines["mj"], title]
    for a in moving:
        a.set_animated(True)
    canvas = cast("FigureCanvasAgg", fig.canvas)  # the Agg backend (set above)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in frames:
        canvas.restore_region(background)
        for a in draw(k):
            ax.draw_artist(a)
        canvas.blit(fig.bbox)
        rgba = np.asarray(canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[:, :, :3]).quantize(colors=32, dither=Image.Dither.NONE))
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=int(1000 / ANIMATION_FPS),
        loop=0,
    )
    plt.close(fig)


# --------------------------------------------------------------------------------------
# HTML


def _fmt(v: Any) -> str:
    try:
        return f"{float(v):.3e}"
    except (TypeError, ValueError):
        return html.escape(str(v))


def _unit(u: str) -> str:
    return html.escape(unit_text(u))


def _check_rows(checks: list[dict[str, Any]], colour: dict[str, Any]) -> str:
    rows = []
    for c in checks:
        sev = c["severity"]
        gate = "" if c["gate"] else " (realism)"
        cmp_ = "&ge;" if c["kind"] == "min" else "&le;"
        sp = c.get("suspects") or []
        sus = (
            f"<br><b>suspect</b>: {html.escape(sp[0]['parameter'])}: "
            f"{html.escape(suspect_estimate(sp[0]))}"
            if sp and sev == "fail"
            else ""
        )
        rows.append(
            f"<tr><td style='color:{colour[sev]};font-weight:bold'>{sev.upper()}{gate}</td>"
            f"<td>{html.escape(c['scenario'])}</td><td>{html.escape(c['name'])}</td>"
            f"<td style='text-align:right'>{_fmt(c['value'])}{_unit(c['unit'])}</td>"
            f"<td>{cmp_} {_fmt(c['budget'])}{_unit(c['unit'])}</td>"
            f"<td>{html.escape(c['detail'])}{sus}</td></tr>"
        )
    head = (
        "<tr><th>result</th><th>scenario</th><th>check</th><th>value</th><th>budget</th>"
        "<th>what</th></tr>"
    )
    return f"<table>{head}{''.join(rows)}</table>"


def inside(folder: Path, name: str, what: str, suffix: str) -> Path:
    """``folder / name`` for a ``name`` read from a report: a plain file name (text, no path
    separator, no ``..``, not absolute, not hidden, no control character) ending in
    ``suffix``, which, if it exists, is (or links to) a regular file inside ``folder``. Else an
    :class:`~dualarm.errors.InputError` naming the entry: a copied report cannot make a
    command read or write outside its folder."""
    from dualarm.errors import InputError

    where = folder / "report.json"
    ok = (
        isinstance(name, str)
        and name.endswith(suffix)
        and len(name) > len(suffix)
        and not name.startswith(".")
        and "/" not in name
        and "\\" not in name
        and all(ord(ch) >= 32 and ch != "\x7f" for ch in name)
    )
    if not ok:
        raise InputError(
            where, f"{what} {name!r} is not a plain {suffix} file name inside {folder}"
        )
    p = folder / name
    if p.is_symlink() or p.exists():
        target = p.resolve()
        if target.parent != folder.resolve() or not target.is_file():
            raise InputError(where, f"{what} {name!r} leads outside {folder} or is not a file")
    return p


def _embed(out_dir: Path, name: str, mime: str, style: str) -> str:
    suffix = "." + mime.split("/")[1]
    p = inside(out_dir, name, "artifact", suffix)
    if not p.exists():
        return ""
    b64 = base64.b64encode(p.read_bytes()).decode()
    return f"<img alt='{html.escape(name)}' style='{style}' src='data:{mime};base64,{b64}'/>"


def spatial_figures_html(scenarios: list[dict[str, Any]], out_dir: Path) -> str:
    """The 3-D scenarios' drawings of a report (:data:`SPATIAL_RUN` entries): per scenario its
    frames of both plants (or why none were drawn) and its signals, embedded."""

    def motion(s: dict[str, Any]) -> str:
        if s.get("frames_missing"):
            return f"<p>3-D frames not drawn: {html.escape(s['frames_missing'])}</p>"
        return _embed(out_dir, s["frames"], "image/png", "max-width:100%")

    return "".join(
        f"<h3>{html.escape(s['name'])}</h3>"
        + motion(s)
        + (_embed(out_dir, s["figure"], "image/png", "max-width:100%") if s["figure"] else "")
        for s in scenarios
    )


def render_html(doc: dict[str, Any], out_dir: Path) -> str:
    """Self-contained HTML of a report (PNG panels and GIF animations embedded as base64).

    Read from the top: the verdict and its counts, the first gating failure, the animations,
    every gating failure and warning, the realism checks beyond budget, the suspects; the
    passing checks are folded away below them, the figures last."""
    s = doc["summary"]
    colour = {"pass": "#1b7f3b", "warn": "#b8860b", "fail": "#b22222", "na": "#777777"}
    order = {"fail": 0, "warn": 1, "pass": 2, "na": 3}
    checks = sorted(doc["checks"], key=lambda c: (order[c["severity"]], not c["gate"]))
    gating_bad = [c for c in checks if c["gate"] and c["severity"] in ("warn", "fail")]
    realism_bad = [c for c in checks if not c["gate"] and c["severity"] in ("warn", "fail")]
    passes = [c for c in checks if c["severity"] == "pass"]
    na = [c for c in checks if c["severity"] == "na"]
    na_html = (
        "<h2>Not applicable (not a pass: these checks ask nothing of this run)</h2><table>"
        "<tr><th>scenario</th><th>check</th><th>why it does not apply</th></tr>"
        + "".join(
            f"<tr><td>{html.escape(c['scenario'])}</td><td>{html.escape(c['name'])}</td>"
            f"<td>{html.escape(c.get('na') or c['detail'])}</td></tr>"
            for c in na
        )
        + "</table>"
        if na
        else ""
    )
    first = next((c for c in gating_bad if c["severity"] == "fail"), None)
    if first is not None:
        cmp_ = "&ge;" if first["kind"] == "min" else "&le;"
        first_html = (
            f"<div class='first'><b>First failure</b>: {html.escape(first['scenario'])} "
            f"<b>{html.escape(first['name'])}</b> = {_fmt(first['value'])}{_unit(first['unit'])}"
            f", budget {cmp_} {_fmt(first['budget'])}{_unit(first['unit'])}. "
            f"{html.escape(first['detail'])}</div>"
        )
    else:
        first_html = "<p>No gating check failed.</p>"
    bad_html = (
        "<h2>Gating failures and warnings</h2>" + _check_rows(gating_bad, colour)
        if gating_bad
        else ""
    )
    realism_html = (
        "<h2>Realism checks beyond budget (contact variant; never gating)</h2>"
        + _check_rows(realism_bad, colour)
        if realism_bad
        else ""
    )
    anims = "".join(
        f"<figure style='display:inline-block;margin:4px'>"
        f"{_embed(out_dir, g, 'image/gif', 'image-rendering:pixelated')}"
        f"<figcaption style='font-size:12px'>{html.escape(g[: -len('.gif')])}</figcaption></figure>"
        for g in doc["artifacts"].get("gif", [])
    )
    figs = "".join(
        f"<h3>{html.escape(png)}</h3>{_embed(out_dir, png, 'image/png', 'max-width:100%')}"
        for png in doc["artifacts"].get("png", [])
    )
    spatial = (
        "<h2>3-D scenarios</h2><p>Two real arms holding one object (scenes): each run's frames "
        "on both plants, then its signals (Rust solid, MuJoCo dashed, setpoints dotted). Their "
        "checks are in the tables above, under the scenario's name.</p>"
        + spatial_figures_html(doc["spatial"]["scenarios"], out_dir)
        if doc.get("spatial")
        else ""
    )
    v = doc["versions"]
    meta = (
        f"suite <b>{html.escape(doc['suite'])}</b>, controller "
        f"{html.escape(str(doc.get('controller', 'scenario')))}, commit "
        f"{html.escape(doc['commit'])}, created {html.escape(doc['created'])}, "
        f"{doc['wall_s']:.1f} s wall; "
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
    planar = (
        f"""<p style="font-size:12px">Model {html.escape(doc["model"]["file"])}
(sha256 {doc["model"]["sha256"][:12]}); scenarios:</p><ul style="font-size:12px">{scen}</ul>"""
        if "model" in doc
        else ""
    )
    anims_caption = (
        """<p style="font-size:12px;margin-top:0">The runs: Rust blue solid, MuJoCo red dashed,
real time; contact events and an early stop in each title.</p>"""
        if anims
        else ""
    )
    if figs:
        figs = f"""<h2>Figures</h2>
<p>Per controller the paper's six panels (Figs. 2, 3): Rust closed-chain plant solid, MuJoCo
dashed, setpoints dotted, the MuJoCo - Rust difference beneath each panel; slip (orange) and
separation (grey) shaded, an early stop as a red line.</p>
{figs}"""
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>dualarm report: {html.escape(doc["suite"])}</title>
<style>body{{font-family:sans-serif;margin:1.2em;max-width:1500px}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}
th{{background:#eee}}h1{{margin:0.2em 0}}h2{{font-size:1.15em;margin:0.8em 0 0.3em}}
.first{{border-left:5px solid #b22222;background:#fbeaea;padding:6px 10px;margin:6px 0}}
</style></head><body>
<h1 id="verdict">dualarm validation:
<span style="color:{colour[s["verdict"]]}">{s["verdict"].upper()}</span></h1>
<p id="summary"><b>{html.escape(summary_line(s))}</b></p>
{first_html}
<div id="animations">{anims}</div>
{anims_caption}
{bad_html}
{realism_html}
{suspects}
<details><summary><b>{len(passes)} passing checks</b> (click to show)</summary>
{_check_rows(passes, colour)}</details>
{na_html}
<p style="font-size:12px">{meta}</p>
{planar}
{events}
{figs}
{spatial}
</body></html>
"""


# --------------------------------------------------------------------------------------
# writing


#: The drawings of :meth:`ReportWriter.figures_and_animations` while its forked workers run.
_RENDER: list[tuple[Any, ...]] = []


def _render_one(i: int) -> None:
    draw, args = _RENDER[i]
    draw(*args)


class ReportWriter:
    """Collects the artifacts of one report in a temporary directory beside ``out_dir`` and
    moves them into place in :meth:`commit` (the old report is replaced only then)."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        check_replaceable(self.out_dir, "report")
        self.tmp = new_stage(self.out_dir)
        self.png: list[str] = []
        self.gif: list[str] = []
        self.traces: list[str] = []

    def trace(self, name: str, tr: dict[str, Any]) -> None:
        """Add a trace file ``name.npz``."""
        trace.save_npz(self.tmp / f"{name}.npz", tr)
        self.traces.append(f"{name}.npz")

    def figures_and_animations(self, runs: list[tuple[Any, ...]], workers: int = 1) -> None:
        """Add the six-panel figure (PNG) and the animation (GIF) of every ``(model, name,
        rust, mj, variant)`` of ``runs``, drawn in up to ``workers`` forked processes
        (matplotlib holds the GIL, so threads would not help; a forked child inherits the
        traces instead of receiving them).
        The files and their order do not depend on ``workers``; an exception in a drawing
        (Ctrl-C included) is raised here."""
        global _RENDER
        jobs = []
        for model, name, rust, mj, variant in runs:
            for draw, ext, names in (
                (controller_figure, "png", self.png),
                (animation_gif, "gif", self.gif),
            ):
                fname = f"{name}_{variant}.{ext}"
                jobs.append((draw, (model, name, rust, mj, variant, self.tmp / fname)))
                names.append(fname)
        import multiprocessing as mp

        if workers <= 1 or len(jobs) <= 1 or "fork" not in mp.get_all_start_methods():
            for draw, args in jobs:
                draw(*args)
            return
        import concurrent.futures as cf

        from dualarm.workers import init_worker, kill_pool

        _RENDER = jobs
        try:
            ctx = mp.get_context("fork")
            n = min(workers, len(jobs))
            with cf.ProcessPoolExecutor(n, mp_context=ctx, initializer=init_worker) as ex:
                try:
                    list(ex.map(_render_one, range(len(jobs))))
                except BaseException:
                    kill_pool(ex)  # Ctrl-C: do not wait for the drawings in flight
                    raise
        finally:
            _RENDER = []

    def commit(self, doc: dict[str, Any], wall_from: float | None = None) -> Path:
        """Write report.json and report.html, then move the directory into place;
        ``wall_from`` (a ``time.perf_counter()``) sets ``wall_s`` to the time until now."""
        import time

        doc["artifacts"] = {
            "html": "report.html",
            "json": "report.json",
            "png": self.png,
            "gif": self.gif,
            "traces": self.traces,
        }
        if wall_from is not None:
            doc["wall_s"] = float(time.perf_counter() - wall_from)
        (self.tmp / "report.json").write_text(json.dumps(doc, indent=2))
        (self.tmp / "report.html").write_text(render_html(doc, self.tmp))
        return commit_stage(self.tmp, self.out_dir, "report")

    def abort(self) -> None:
        """Remove the temporary directory (nothing of the new report remains)."""
        shutil.rmtree(self.tmp, ignore_errors=True)


def read_report(report_dir: Path) -> dict[str, Any]:
    """``DIR/report.json`` of a report folder, read as untrusted input (:mod:`dualarm.inputs`,
    :func:`inside`); its schema is the caller's to check."""
    from dualarm.errors import InputError
    from dualarm.inputs import read_json

    if not Path(report_dir).is_dir():
        raise InputError(report_dir, "not a folder: expected a report folder")
    doc: dict[str, Any] = read_json(
        inside(Path(report_dir), "report.json", "report", ".json"), "dualarm report"
    )
    return doc


def rerender(
    report_dir: Path,
    spatial_drawings: Callable[[Path, list[Any]], Sequence[tuple[Path, Callable[[Path], Any]]]]
    | None = None,
) -> Path:
    """``dualarm report DIR``: rebuild the PNGs and report.html from report.json + traces.

    The folder is untrusted (a downloaded CI artifact): ``report.json`` is read through
    :mod:`dualarm.inputs`, every name in it must be a plain file name inside DIR
    (:func:`inside`), and every trace must load (:func:`dualarm.outputs.trace.load`), all before
    anything is written; a refusal is an :class:`~dualarm.errors.InputError` naming the entry.
    ``spatial_drawings(report_dir, entries)``: what to draw again for the report's 3-D
    scenarios (``--suite all``), checked the same way
    (:func:`dualarm.spatial.spatial_suite.spatial_drawings`)."""
    import dualarm
    from dualarm.errors import InputError

    report_dir = Path(report_dir)
    doc = read_report(report_dir)
    if doc.get("schema") == "dualarm.report/2":  # the same document without its 3-D part
        doc = dict(doc, schema=SCHEMA)
    problems = validate_schema(doc)
    if problems:
        raise InputError(report_dir / "report.json", f"not a {SCHEMA} report: {problems[:3]}")
    art = doc["artifacts"]
    for key, suffix in (("png", ".png"), ("gif", ".gif"), ("traces", ".npz")):
        for name in art.get(key, []):
            inside(report_dir, name, f"artifacts.{key} entry", suffix)
    for key, suffix in (("html", ".html"), ("json", ".json")):
        if key in art:
            inside(report_dir, art[key], f"artifacts.{key}", suffix)
    default = (
        dualarm.model_from_json(json.dumps(doc["model"]["content"]), doc["model"]["file"])
        if "model" in doc
        else None
    )
    models = {}  # each scenario's own model: --suite all mixes the paper's arms and the rigid's
    for s in doc["scenarios"]:
        inline = (s.get("content") or {}).get("model")
        if isinstance(inline, dict):
            models[s["name"]] = dualarm.model_from_json(json.dumps(inline), s["file"])
    drawings = []
    for png in art["png"]:
        name, _, variant = png[: -len(".png")].rpartition("_")
        if not name or variant not in ("pads", "contact"):
            raise InputError(
                report_dir / "report.json",
                f"artifacts.png entry {png!r} is not <scenario>_<pads|contact>.png",
            )
        model = models.get(name, default)
        if model is None:
            raise InputError(
                report_dir / "report.json", f"artifacts.png entry {png!r}: the report has no model"
            )
        files = [f"{name}_rust.npz", f"{name}_mujoco-{variant}.npz"]
        rust, mj = (dict(trace.load(inside(report_dir, f, "trace", ".npz"))) for f in files)
        drawings.append((png, controller_figure, (model, name, rust, mj, variant)))
        gif = f"{name}_{variant}.gif"
        if gif in art.get("gif", []):
            drawings.append((gif, animation_gif, (model, name, rust, mj, variant)))
    more: Sequence[tuple[Path, Callable[[Path], Any]]] = ()
    if doc.get("spatial") and spatial_drawings is not None:
        more = spatial_drawings(report_dir, doc["spatial"]["scenarios"])
    for fname, draw, args in drawings:
        write_file_atomic(report_dir / fname, partial(draw, *args))
    for png, draw_more in more:
        write_file_atomic(png, draw_more)
    write_file_atomic(
        report_dir / "report.html", lambda p: p.write_text(render_html(doc, report_dir))
    )
    return report_dir / "report.html"
