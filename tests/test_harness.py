"""The cross-validation harness: the paper suite passes, the gate catches a wrong model and a
wrong controller, forces are read right, exit codes, report schema, atomic reports."""

import json
from pathlib import Path

import numpy as np
import pytest

import dualarm
from dualarm import suite
from dualarm.cli import main
from dualarm.errors import SimulationError
from dualarm.levels import claims, closed_loop
from dualarm.outputs import report
from dualarm.reference.mujoco_plant import MujocoPlant, run_mujoco
from dualarm.reference.settings import RunSettings

from .conftest import MODELS, short_scenario


@pytest.fixture(scope="module")
def scenarios():
    return [dualarm.load_scenario(MODELS / f) for f in suite.SUITES["paper"]]


def _paper_checks(suite_all):
    """The paper scenarios' checks in the session's one ``--suite all`` report (L1's are the
    model's: scenario ``paper``)."""
    names = {Path(f).stem for f in suite.SUITES["paper"]} | {"paper"}
    return [c for c in suite_all["doc"]["checks"] if c["scenario"] in names]


@pytest.mark.e2e
def test_paper_suite_passes_on_pads_for_both_controllers(suite_all):
    checks = _paper_checks(suite_all)
    fails = [
        f"{c['scenario']} {c['name']} = {c['value']} (budget {c['budget']:.1e})"
        for c in checks
        if c["severity"] == "fail" and c["gate"]  # the contact variant's realism checks warn
    ]
    assert not fails, fails
    assert {c["level"] for c in checks} == {"L1", "L2", "L3", "L4"}
    for name in ("paper_rac", "paper_impedance"):
        l3 = [c for c in checks if c["scenario"] == name and c["name"].startswith("L3 pads")]
        assert len(l3) == 7  # five signals, reference converged, run completed


@pytest.mark.unit
@pytest.mark.parametrize("name", ["paper", "rigid", "all"])
def test_each_suite_selects_its_scenarios_and_all_is_paper_then_rigid(name, monkeypatch, tmp_path):
    """``--suite NAME`` runs exactly the files of ``suite.SUITES[NAME]`` (the README test runs
    ``--suite all``; ``--suite rigid`` and ``--suite paper`` select parts of it)."""
    seen = []

    def record(scenarios, *a, **k):
        seen.extend(Path(s.file).name for s in scenarios)
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(suite, "run_suite", record)
    assert main(["validate", "--suite", name, "--out", str(tmp_path / "r"), "--quiet"]) == 130
    assert seen == suite.SUITES[name]
    assert suite.SUITES["all"] == suite.SUITES["paper"] + suite.SUITES["rigid"]


def _wrong_mass_scenario(name):
    doc = json.loads((MODELS / name).read_text())
    model = json.loads((MODELS / "paper.json").read_text())
    model["arms"][0]["masses"][0] *= 1.01
    doc["model"] = model
    return dualarm.scenario_from_json(json.dumps(doc), "wrong_mass.json", MODELS)


@pytest.mark.e2e
def test_suite_fails_when_the_rust_model_is_off_by_one_percent(scenarios, suite_all):
    """Link 1 of arm 1 1% heavier in the Rust model than in MuJoCo: L1 (M) and the open-loop
    level fail by orders of magnitude; the closed loop hides most of it by feedback, but its L3
    differences still grow well above the correct model's."""
    wrong = _wrong_mass_scenario("paper_rac.json")
    res = suite.run_suite([wrong], ["pads"], 1.0, mujoco_model=scenarios[0].model)
    failing = {c.name: c for c in res.checks if c.gating_failure}
    for name in ("L2 free arms joints", "L2 closed chain joints"):
        assert name in failing, sorted(failing)
        assert failing[name].value > 20 * failing[name].budget
    good = {c["name"]: c["value"] for c in _paper_checks(suite_all) if c["scenario"] == "paper_rac"}
    bad = {c.name: c.value for c in res.checks}
    assert bad["L3 pads joints"] > 10 * good["L3 pads joints"]


class FlippedSign:
    """A user controller (the documented protocol): the real controller with the sign of one
    joint torque flipped."""

    def __init__(self, scenario):
        self.inner = dualarm.Controller(scenario)

    def step(self, t, x, v, f):
        tau, _ = self.inner.step(t, x, v, f)
        tau[1] = -tau[1]
        return tau


@pytest.mark.e2e
def test_gate_catches_a_flipped_torque_sign(scenarios):
    s = scenarios[0]
    tol = suite.load_tolerances()
    runs = closed_loop.runs(s, "pads", RunSettings.from_budgets(tol))
    runs["mujoco"] = run_mujoco(s, "pads", controller=FlippedSign(s), substeps=8)
    checks = closed_loop.l3_checks(s, "pads", runs, tol["L3"], 1.0, localize_failures=False)
    assert any(c.gating_failure for c in checks)
    mj = runs["mujoco"]
    l4 = claims.l4_checks(
        s.name, "mujoco-pads", mj, None, suite.load_tolerances()["L4"]["paper_rac"], 1.0
    )
    assert any(c.gating_failure for c in l4)


@pytest.mark.unit
def test_initial_squeeze_is_k_delta_on_both_plants(scenarios):
    """One physical force on both plants: at the initial grasp, at rest, each plant's force on
    the object along the inward normal is K_stiff delta_0 (5 N) to 1e-9 N; MuJoCo's is read
    from its force sensors and excludes the pad's inertia."""
    s = scenarios[0]
    k, d0 = s.model.contact["K_stiff"], s.model.grasp["delta_0"]
    nu = np.array([[1.0, 0.0], [-1.0, 0.0]])  # object at theta = 0
    for f in (MujocoPlant(s, "pads").forces(), dualarm.RustPlant(s).state()["F"]):
        fn = np.sum(f.reshape(2, 2) * nu, axis=1)
        np.testing.assert_allclose(fn, k * d0, atol=1e-9)


@pytest.mark.e2e
@pytest.mark.parametrize("name", ["paper_rac.json", "paper_impedance.json"])
def test_closed_loop_internal_force_agrees_within_1mN(name):
    """Pad-to-object force on both plants: V_I agrees to <= 1 mN after 50 ms (it was 20.7 mN
    with MuJoCo's tip-to-pad connect force, which holds m_pad a_pad)."""
    s = dualarm.load_scenario(MODELS / name)
    rust, mj = dualarm.simulate(s), run_mujoco(s, "pads", substeps=8)
    after = rust["t"] >= 0.05
    assert np.max(np.abs(rust["V_I"] - mj["V_I"])[after]) <= 1e-3


@pytest.mark.unit
def test_contact_variant_calibrated_to_k_delta(scenarios):
    f = MujocoPlant(scenarios[0], "contact").forces()
    assert f[0] == pytest.approx(5.0, rel=0.01)
    assert f[2] == pytest.approx(-5.0, rel=0.01)


@pytest.mark.unit
def test_mujoco_warning_ends_the_run_with_its_name(scenarios, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    plant = MujocoPlant(scenarios[0], "pads")
    with pytest.raises(SimulationError, match="mjWARN_BAD") as e:
        for _ in range(3):
            plant.step(np.full(6, 1e200))
    assert "The simulation is unstable" in str(e.value)  # MuJoCo's own text
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT left in the working folder
    assert "WARNING" not in capfd.readouterr().err  # nor printed


@pytest.mark.e2e
def test_cli_exit_codes(tmp_path, suite_all):
    # exit 0: the session's --suite all run (the README's command), its report whole
    assert suite_all["rc"] == 0, suite_all["stderr"]
    doc, out = suite_all["doc"], suite_all["out"]
    assert report.validate_schema(doc) == []
    assert doc["summary"]["verdict"] == "pass" and doc["summary"]["gate"]["fail"] == 0
    for f in doc["artifacts"]["png"] + doc["artifacts"]["traces"] + ["report.html"]:
        assert (out / f).stat().st_size > 0
    # exit 1: a failing gate (a short run against budgets 1e4 times tighter)
    tight = main(
        [
            "validate",
            "--scenario",
            str(short_scenario(tmp_path, 0.1)),
            "--variant",
            "pads",
            "--out",
            str(tmp_path / "tight"),
            "--tol-scale",
            "1e-4",
            "--quiet",
        ]
    )
    assert tight == 1
    assert (tmp_path / "tight" / "report.html").exists()  # a failed check still writes all
    assert main(["validate", "--suite", "nope"]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["validate", "--scenario", str(bad)]) == 2
    assert main(["validate", "--tol-scale", "-1", "--out", str(tmp_path / "x")]) == 2


@pytest.mark.e2e
def test_suite_all_holds_the_planar_and_the_3d_scenarios_in_one_report(tmp_path, suite_all):
    """``--suite all`` runs paper, rigid and spatial into one report: the 3-D scenarios'
    checks beside the planar ones (0 gating warnings, 0 failures), their entries, traces,
    figures and frames in the folder and the page; ``dualarm report`` draws it again, the
    same bytes."""
    import shutil

    from dualarm.spatial.spatial_suite import SPATIAL

    doc, out = suite_all["doc"], suite_all["out"]
    want = {Path(f).stem for fs in SPATIAL.values() for f in fs}
    entries = doc["spatial"]["scenarios"]
    assert {e["name"] for e in entries} == want
    scenarios = {c["scenario"] for c in doc["checks"]}
    assert want <= scenarios and {s["name"] for s in doc["scenarios"]} <= scenarios
    gate = doc["summary"]["gate"]
    assert gate["warn"] == 0 and gate["fail"] == 0, gate
    page = (out / "report.html").read_text()
    assert "<h2>3-D scenarios</h2>" in page
    for e in entries:
        assert all((out / t).is_file() for t in e["traces"]) and (out / e["figure"]).is_file()
        assert e["frames_missing"] or (out / e["frames"]).is_file()
        assert not Path(e["file"]).is_absolute() and not Path(e["scene"]).is_absolute()
    copy = tmp_path / "all"
    shutil.copytree(out, copy)
    # a rigid scenario's panels too: they were drawn with the paper's 3-link model (IndexError)
    rigid = next(p for p in doc["artifacts"]["png"] if p.startswith("paper_rigid_"))
    drawn = ["report.html", entries[0]["figure"], doc["artifacts"]["png"][0], rigid]
    before = {n: (copy / n).read_bytes() for n in drawn}
    for n in drawn:
        (copy / n).unlink()
    assert main(["report", str(copy)]) == 0
    assert {n: (copy / n).read_bytes() for n in drawn} == before


@pytest.mark.e2e
def test_report_schema_rejects_broken_documents(tmp_path):
    scenario = str(short_scenario(tmp_path, 0.1))
    main(["validate", "--scenario", scenario, "--variant", "pads", "--out", str(tmp_path / "r"),
          "--quiet"])  # fmt: skip
    doc = json.loads((tmp_path / "r" / "report.json").read_text())
    assert report.validate_schema(doc) == []
    broken = dict(doc)
    del broken["commit"]
    broken["checks"] = [dict(doc["checks"][0], severity="maybe")]
    problems = report.validate_schema(broken)
    assert any("commit" in p for p in problems)
    assert any("severity" in p for p in problems)
    # dualarm report DIR re-renders from the saved JSON and traces
    (tmp_path / "r" / "report.html").unlink()
    assert main(["report", str(tmp_path / "r")]) == 0
    assert "dualarm validation" in (tmp_path / "r" / "report.html").read_text()


@pytest.mark.e2e
@pytest.mark.parametrize("threads", ["1", "2"])  # figures drawn here, or in forked workers
def test_interrupted_run_leaves_no_half_written_report(tmp_path, monkeypatch, scenarios, threads):
    monkeypatch.setenv("DUALARM_THREADS", threads)
    out = tmp_path / "paper"
    out.mkdir()
    old = {"schema": "dualarm.report/1", "old": True}
    (out / "report.json").write_text(json.dumps(old))
    short = [dualarm.load_scenario(short_scenario(tmp_path, 0.1))]
    res = suite.run_suite(short, ["pads"], 1.0)

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "controller_figure", boom)
    with pytest.raises(KeyboardInterrupt):
        suite.build_report("paper", short, res, 1.0, out, ["pads"])
    assert json.loads((out / "report.json").read_text()) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "paper",
        "short.json",
    ]  # no temp dir left behind


@pytest.mark.e2e
def test_simulate_cli_writes_npz(tmp_path):
    out = tmp_path / "t.npz"
    scen = short_scenario(tmp_path, 0.2, "paper_impedance.json")
    assert main(["simulate", str(scen), "--plant", "mujoco", "-o", str(out)]) == 0
    tr = dualarm.outputs.trace.load(out)
    assert tr["q"].shape == (200, 6)  # 0.2 s at 1 kHz
    assert tr["failure"] is None


@pytest.mark.e2e
@pytest.mark.parametrize("extra", [[], ["--tol-scale", "2"]], ids=["all", "tol-scale"])
def test_suite_all_leaves_its_3d_part_out_with_a_planar_only_option(
    tmp_path, monkeypatch, capsys, extra
):
    """``--suite all`` holds the 3-D suite, except with an option that speaks of planar runs
    only (``--controller``, ``--tol-scale``, ``--mjcf``): then it runs its planar scenarios, as
    before it held the 3-D ones, and says so (the 3-D suite is stubbed out here: its own run is
    the session's README run)."""
    from dualarm import suite
    from dualarm.spatial import spatial_suite

    monkeypatch.setitem(suite.SUITES, "all", [str(short_scenario(tmp_path, 0.1))])
    called = []
    monkeypatch.setattr(spatial_suite, "shipped_runs", lambda: called.append(1) or {})
    monkeypatch.setattr(spatial_suite, "run", lambda runs, user, progress, states: ([], [], {}))
    out = tmp_path / "r"
    assert main(["validate", "--suite", "all", "--variant", "pads", "--out", str(out), "--quiet",
                 *extra]) in (0, 1)  # fmt: skip
    doc = json.loads((out / "report.json").read_text())
    err = capsys.readouterr().err
    if extra:
        assert called == [] and "spatial" not in doc
        assert "--suite all without its 3-D scenarios: --tol-scale applies to planar" in err
    else:
        assert called == [1] and doc["spatial"] == {"scenarios": []} and "note" not in err


@pytest.mark.unit
def test_suite_arms_runs_the_scenes_of_three_arms_and_of_one_robot_file(tmp_path, monkeypatch):
    """``--suite arms``: Baxter's two arms from its one file and the three Pandas, each scene
    with its RAC and impedance scenarios, read and built before any work (the runs stubbed
    out; each scenario's own validate is an e2e test)."""
    from dualarm.spatial import spatial_suite

    seen = {}

    def run(runs, user, progress, states):
        seen.update({Path(k).name: [f.name for f, _ in v] for k, v in runs.items()})
        return [], [], {}

    monkeypatch.setattr(spatial_suite, "run", run)
    out = tmp_path / "r"
    assert main(["validate", "--suite", "arms", "--out", str(out), "--quiet"]) in (0, 1)
    assert seen == spatial_suite.ARMS  # what the table says, read and built
    assert set(seen) == {f"{s}.json" for s in ("baxter_box_rigid", "three_pandas_box_rigid",
                                               "three_pandas_box_point")}  # fmt: skip
    for scene, files in seen.items():  # each with its RAC and impedance
        assert files == [scene.replace(".json", f"_{c}.json") for c in ("rac", "impedance")]
    assert json.loads((out / "report.json").read_text())["spatial"] == {"scenarios": []}


@pytest.mark.unit
def test_validate_takes_a_shipped_3d_scenario_by_its_name():
    """``dualarm validate --scenario two_pandas_box_point_rac``, as the planar names and the
    other commands: the 3-D path, its file and scene found (it was read as a planar file and
    refused, "model = <missing>")."""
    import argparse

    from dualarm.spatial import spatial_suite

    names = ["three_pandas_box_point_rac", "baxter_box_rigid_rac"]
    args = argparse.Namespace(suite="paper", scene=None, controller=None, scenario=names)
    assert suite.spatial_request(args)
    runs, name, user, _ = spatial_suite.requested(args)
    assert name == "custom" and user is None
    assert {Path(k).name: [f.name for f, _ in v] for k, v in runs.items()} == {
        "three_pandas_box_point.json": ["three_pandas_box_point_rac.json"],
        "baxter_box_rigid.json": ["baxter_box_rigid_rac.json"],
    }
    args.scenario = ["paper_rac"]  # a planar name stays planar
    assert not suite.spatial_request(args)
