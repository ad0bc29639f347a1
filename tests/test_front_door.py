"""The front door: one vocabulary in console, HTML, JSON, JUnit and Markdown; a report that
reads from the top and re-renders anywhere; your own controller through the gate; the MuJoCo
plant with the Rust plant's API; `view` without a display."""

import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import dualarm
from dualarm.cli import main
from dualarm.gate.checks import summary_line

from .conftest import MODELS, ROOT

PD = f"{ROOT / 'examples' / 'pd_controller.py'}:PDInternalForce"


def _validate_rac(out, *extra) -> int:
    """``dualarm validate`` of the paper RAC scenario on pads into ``out``, plus ``extra``."""
    argv = ["validate", "--scenario", str(MODELS / "paper_rac.json"), "--variant", "pads"]
    return main([*argv, "--out", str(out), "--quiet", *extra])


@pytest.fixture(scope="module")
def failing(tmp_path_factory):
    """A report with gating failures: the paper RAC scenario against budgets 20x tighter."""
    d = tmp_path_factory.mktemp("failing")
    argv = [
        sys.executable,
        "-m",
        "dualarm",
        "validate",
        "--scenario",
        str(MODELS / "paper_rac.json"),
        "--variant",
        "pads",
        "--tol-scale",
        "0.05",
        "--out",
        str(d / "rep"),
        "--junit",
        str(d / "junit.xml"),
        "--summary-md",
        str(d / "summary.md"),
        "--quiet",
    ]
    r = subprocess.run(argv, cwd=d, capture_output=True, text=True, timeout=600)
    return r, d


@pytest.mark.e2e
def test_every_output_counts_the_same(failing):
    r, d = failing
    assert r.returncode == 1, r.stderr
    doc = json.loads((d / "rep" / "report.json").read_text())
    from dualarm.outputs import report

    assert report.validate_schema(doc) == []  # schemas/report.schema.json, suspects included
    s = doc["summary"]
    assert s["verdict"] == "fail" and s["gate"]["fail"] > 0
    line = summary_line(s)
    assert r.stdout.splitlines()[-2] == line  # the console
    assert line in (d / "rep" / "report.html").read_text()  # the HTML
    assert line in (d / "summary.md").read_text().splitlines()[0]  # the Markdown
    root = ET.parse(d / "junit.xml").getroot()
    assert root.get("name") == "dualarm" and int(root.get("failures")) == s["gate"]["fail"]
    assert len(root.findall(".//failure")) == s["gate"]["fail"]
    assert len(root.findall(".//testcase")) == len(doc["checks"])
    fail = root.find(".//failure")
    assert "<=" in fail.get("message") or ">=" in fail.get("message")


@pytest.mark.e2e
def test_html_reads_from_the_top(failing):
    _, d = failing
    doc = json.loads((d / "rep" / "report.json").read_text())
    text = (d / "rep" / "report.html").read_text()
    first = next(c for c in doc["checks"] if c["gate"] and c["severity"] == "fail")
    i_verdict = text.index('id="verdict"')
    i_first = text.index("First failure")
    i_anim = text.index("data:image/gif;base64")
    i_pass = text.index(">PASS<")
    assert i_verdict < i_first < i_anim < i_pass
    assert first["name"] in text[i_first : i_first + 500]
    assert text.index("<details>") < i_pass  # passes folded away
    assert len(doc["artifacts"]["gif"]) == 1


@pytest.mark.e2e
def test_report_is_self_contained_and_re_renders_elsewhere(failing, tmp_path):
    _, d = failing
    doc_text = (d / "rep" / "report.json").read_text()
    assert str(ROOT) not in doc_text and str(d) not in doc_text  # no absolute paths
    doc = json.loads(doc_text)
    assert doc["model"]["content"]["object"]["mass"] == 2.0
    scen = doc["scenarios"][0]["content"]
    assert isinstance(scen["model"], dict)  # the model inlined: rebuilds anywhere
    assert dualarm.scenario_from_json(json.dumps(scen)).name == "paper_rac"
    moved = tmp_path / "elsewhere" / "rep"
    shutil.copytree(d / "rep", moved)
    (moved / "report.html").unlink()
    r = subprocess.run(
        [sys.executable, "-m", "dualarm", "report", "rep"],
        cwd=moved.parent,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "First failure" in (moved / "report.html").read_text()


@pytest.mark.unit
def test_junit_never_replaces_a_file_of_yours(tmp_path, capsys):
    mine = tmp_path / "junit.xml"
    mine.write_text("<results>mine</results>")
    assert _validate_rac(tmp_path / "r", "--junit", str(mine)) == 2
    assert "not a dualarm JUnit file" in capsys.readouterr().err
    assert mine.read_text() == "<results>mine</results>"
    assert not (tmp_path / "r").exists()  # refused before any work


@pytest.mark.e2e
def test_summary_md_appends_to_what_is_there(failing, tmp_path):
    _, d = failing
    from dualarm.outputs import ci

    doc = json.loads((d / "rep" / "report.json").read_text())
    md = tmp_path / "step_summary.md"
    md.write_text("# earlier step\n")
    ci.append_markdown(doc, md)
    text = md.read_text()
    assert text.startswith("# earlier step\n") and "dualarm validate" in text
    assert "| FAIL |" in text


class RaisingController:
    def __init__(self, scenario):
        self.n = sum(a.n for a in scenario.model.arms)

    def step(self, t, x, v, F):  # noqa: N803
        if t > 0.0105:
            raise ValueError("boom")
        return np.zeros(self.n)


class InterruptingController(RaisingController):
    def step(self, t, x, v, F):  # noqa: N803
        raise KeyboardInterrupt


@pytest.mark.e2e
def test_your_controller_passes_the_gate_on_both_plants(tmp_path):
    out = tmp_path / "r"
    assert _validate_rac(out, "--controller", PD) == 0
    doc = json.loads((out / "report.json").read_text())
    assert doc["controller"].endswith(":PDInternalForce")
    names = {c["name"] for c in doc["checks"]}
    assert {"L3 pads V_I", "L4 rust V_I within 1%", "L4 mujoco-pads final position error"} <= names
    null = [c for c in doc["checks"] if "null" in c["name"]]
    assert null and all(c["severity"] == "na" for c in null)  # the paper's claims, not yours
    assert all("controller of your own" in c["na"] for c in null)


@pytest.mark.e2e
def test_a_sign_error_in_your_controller_fails_the_gate(tmp_path):
    src = (ROOT / "examples" / "pd_controller.py").read_text()
    bad = tmp_path / "bad_pd.py"
    bad.write_text(
        src.replace("+ j.T @ f_obj[2 * i : 2 * i + 2]", "- j.T @ f_obj[2 * i : 2 * i + 2]")
    )
    assert _validate_rac(tmp_path / "r", "--controller", f"{bad}:PDInternalForce") == 1


@pytest.mark.unit
def test_an_exception_in_your_controller_ends_the_run_naming_it():
    tr = dualarm.simulate(MODELS / "paper_rac.json", controller=RaisingController)
    assert "user controller raised ValueError: boom" in tr.failure
    assert 10 <= len(tr["t"]) <= 12
    from dualarm.reference.mujoco_plant import run_mujoco

    mj = run_mujoco(MODELS / "paper_rac.json", "pads", controller=RaisingController)
    assert "user controller raised ValueError: boom" in mj["failure"]


@pytest.mark.unit
def test_ctrl_c_in_your_controller_interrupts():
    with pytest.raises(KeyboardInterrupt):
        dualarm.simulate(MODELS / "paper_rac.json", controller=InterruptingController)


@pytest.mark.unit
@pytest.mark.parametrize(
    "spec, why",
    [
        ("no_such_module_xyz:Pd", "cannot import"),
        (f"{ROOT / 'examples' / 'pd_controller.py'}:Nope", "has no Nope"),
        ("pd_controller", "expected module:Class"),
        (f"{ROOT / 'examples' / 'missing.py'}:Pd", "cannot import"),
    ],
)
def test_a_controller_that_cannot_be_loaded_is_exit_2(spec, why, tmp_path, capsys):
    assert _validate_rac(tmp_path / "r", "--controller", spec) == 2
    err = capsys.readouterr().err
    assert why in err and len(err.strip().splitlines()) == 1


@pytest.mark.unit
def test_the_mujoco_plant_has_the_rust_plant_api():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    rust, mj = dualarm.RustPlant(s), dualarm.MujocoPlant(s, "pads", substeps=8)
    a, b = rust.state(), mj.state()
    assert set(a) == set(b) == {"t", "x", "v", "F", "delta", "residual", "energy"}
    np.testing.assert_allclose(b["x"], a["x"], atol=1e-12)
    np.testing.assert_allclose(b["F"][[0, 2]], a["F"][[0, 2]], atol=1e-9)  # the squeeze, N
    np.testing.assert_allclose(b["energy"], a["energy"], rtol=1e-9)  # pad springs, J
    tau = np.full(6, 0.5)
    rust.step(tau)
    mj.step(tau)
    np.testing.assert_allclose(mj.state()["x"], rust.state()["x"], atol=1e-7)
    x = a["x"].copy()
    x[0] += 0.01
    mj.reset(x, np.zeros(9))
    assert mj.state()["t"] == 0.0 and mj.state()["x"][0] == pytest.approx(x[0])
    with pytest.raises(dualarm.DimensionError):
        mj.reset(x[:3])


@pytest.mark.unit
def test_view_without_a_display_says_so_and_exits_2(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(MODELS / "paper_rac.json")]) == 2
    err = capsys.readouterr().err
    assert "needs a display" in err and len(err.strip().splitlines()) == 1


@pytest.mark.unit
@pytest.mark.parametrize("scenario", ["paper_rac", "scenes/two_pandas_box_point_rac.json"])
def test_view_on_a_display_that_cannot_be_opened_is_exit_2_naming_it(scenario, capsys, monkeypatch):
    """A display no X server answers (MuJoCo's viewer ended the process with exit 1 from its
    render thread: "could not initialize GLFW"), planar and 3-D: exit 2, one line naming it."""
    monkeypatch.setenv("DISPLAY", ":7391")  # no server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = scenario if scenario == "paper_rac" else str(MODELS / scenario)
    assert main(["view", path]) == 2
    err = capsys.readouterr().err
    assert "the display ':7391' cannot be used" in err and len(err.strip().splitlines()) == 1


@pytest.mark.unit
def test_help_states_the_defaults(capsys):
    with pytest.raises(SystemExit):
        dualarm.cli.build_parser().parse_args(["sweep", "--help"])
    out = capsys.readouterr().out
    assert (
        "(default: 200; a 3-D scenario: 100)" in out
        and "(default: 0)" in out
        and "--max-fail-rate" in out
    )


@pytest.mark.e2e
def test_no_absolute_path_in_a_passing_report_either(tmp_path):
    os.chdir(tmp_path)
    try:
        assert (
            main(
                [
                    "validate",
                    "--scenario",
                    str(MODELS / "paper_impedance.json"),
                    "--variant",
                    "pads",
                    "--quiet",
                ]
            )
            == 0
        )
    finally:
        os.chdir(ROOT)
    doc = (tmp_path / "reports" / "custom" / "report.json").read_text()
    assert str(tmp_path) not in doc


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.release
@pytest.mark.skipif(not _chromium(), reason="no chromium (.ci/run installs it)")
def test_a_browser_shows_verdict_first_failure_and_animation_on_the_first_screen(failing):
    """The HTML as a reader sees it: headless Chromium, a 1280 x 1000 window, no scrolling."""
    from PIL import Image

    _, d = failing
    shot = d / "shot.png"
    r = subprocess.run(
        [
            _chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1280,1000",
            f"--screenshot={shot}",
            (d / "rep" / "report.html").as_uri(),
        ],
        cwd=d,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shot.is_file(), r.stderr[-2000:]
    px = np.asarray(Image.open(shot).convert("RGB")).astype(int)

    def rows_with(rgb, tol=10, min_count=1):
        hit = np.all(np.abs(px - np.array(rgb)) <= tol, axis=2)
        return np.nonzero(hit.sum(axis=1) >= min_count)[0]

    verdict = rows_with((178, 34, 34))  # the FAIL colour
    box = rows_with((251, 234, 234), tol=3, min_count=600)  # the first failure's box
    assert verdict.size and verdict.min() < 80, "the verdict at the top"
    assert box.size and box.min() < 250, "the first failure right below it"
    below = px[box.max() + 1 :]
    r, g, b = below[..., 0], below[..., 1], below[..., 2]
    blue = np.count_nonzero((b - r > 60) & (b > 120))  # Rust, tab:blue
    red = np.count_nonzero((r - b > 100) & (r > 150) & (g < 120))  # MuJoCo, tab:red, and FAILs
    assert blue > 30 and red > 30, "an animation (Rust blue, MuJoCo red) on the first screen"


@pytest.mark.release
@pytest.mark.skipif(not shutil.which("xvfb-run"), reason="no xvfb-run (.ci/run installs it)")
@pytest.mark.parametrize("literal", [False, True])
def test_view_runs_in_a_virtual_display(tmp_path, literal):
    """`dualarm view` in mujoco.viewer under Xvfb: the paper run completes (exit 0); the
    paper-literal RAC diverges and says so (exit 1)."""
    scen = MODELS / "paper_rac.json"
    if literal:
        doc = json.loads(scen.read_text())
        doc["model"] = json.loads((MODELS / "paper.json").read_text())
        doc["controller"]["switches"] = {"tip_velocity_feedback": False, "squeeze_damping": False}
        scen = tmp_path / "literal.json"
        scen.write_text(json.dumps(doc))
    r = subprocess.run(
        [
            "xvfb-run",
            "-a",
            "-s",
            "-screen 0 1280x1024x24",
            sys.executable,
            "-m",
            "dualarm",
            "view",
            str(scen),
            "--speed",
            "8",
            "--no-hold",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == (1 if literal else 0), r.stdout + r.stderr[-2000:]
    if literal:
        assert "run stopped" in r.stdout and "diverged" in r.stdout


@pytest.mark.e2e
def test_bench_reports_every_figure_and_keeps_its_keys(tmp_path):
    """The figures exist and are positive (no timing threshold: performance is measured in
    the bench, not asserted in tests)."""
    from dualarm.tools import bench

    res = bench.run(repeats=1, with_suite=False, progress=lambda m: None)
    for key in (
        "mujoco_step_us",
        "c_bare_step_us",
        "coupled_step_us",
        "rust_plant_step_us",
        "controller_step_us",
        "coupled_over_c_bare",
    ):
        assert res[key] > 0, key
    assert res["threads2_speedup"] > 0 and isinstance(res["profiling_timer_active"], bool)
    assert res["c_bare_timer_step_us"] > 0 and res["coupled_python_step_us"] > 0
    bench.write_json(res, tmp_path / "b.json")
    assert json.loads((tmp_path / "b.json").read_text())["c_bare_step_us"] > 0


@pytest.mark.e2e
def test_shipped_scenarios_run_by_name_from_any_folder(tmp_path, monkeypatch, capsys):
    """The installed command needs no checkout: `paper_rac` names the shipped scenario."""
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "paper_rac", "-o", "t.npz"]) == 0
    assert dualarm.outputs.trace.load(tmp_path / "t.npz")["q"].shape == (4000, 6)
    assert "fallback" not in capsys.readouterr().out  # the paper's arms never need it
    assert main(["simulate", "paper_rac.json", "-o", "t.csv"]) == 0
    assert main(["simulate", "no_such_scenario", "-o", "u.npz"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
    (tmp_path / "paper_rac").mkdir()  # a folder of yours by that name is not a scenario
    assert main(["simulate", "paper_rac", "-o", "v.npz"]) == 2


@pytest.mark.release
@pytest.mark.skipif(not shutil.which("xvfb-run"), reason="no xvfb-run (.ci/run installs it)")
def test_view_runs_a_3d_scenario_in_a_virtual_display(tmp_path):
    """`dualarm view` on a 3-D scenario (two Pandas and a box, cut to 0.5 s): the scene's MuJoCo
    model driven by the Rust controller completes (exit 0)."""
    doc = json.loads((MODELS / "scenes" / "two_pandas_box_rigid_rac.json").read_text())
    doc["scene"] = str(MODELS / "scenes" / doc["scene"])
    doc["duration"] = 0.5
    doc["trajectory"].update(start=0.1, end=0.4)
    scen = tmp_path / "short.json"
    scen.write_text(json.dumps(doc))
    view = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-m", "dualarm",
            "view", str(scen), "--speed", "4", "--no-hold"]  # fmt: skip
    r = subprocess.run(view, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    # your own controller too (in its own process): one that runs, one that raises
    here = ROOT / "tests" / "spatial_delegate.py"
    r = subprocess.run(
        [*view, "--controller", f"{here}:Delegate"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    r = subprocess.run(
        [*view, "--controller", f"{here}:Raises"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 1 and "raised RuntimeError: my bug" in r.stdout, r.stdout + r.stderr
