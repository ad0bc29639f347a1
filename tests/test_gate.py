"""The fidelity gate: budgets from the measured floor, planted errors caught and named, the
user's own MJCF, MuJoCo guards in every level, and the committed sweep and sensitivity
reports."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

import dualarm
from dualarm import suite
from dualarm.cli import main
from dualarm.errors import ModelError
from dualarm.gate import floor
from dualarm.levels import open_loop
from dualarm.reference.mujoco_plant import MujocoPlant
from dualarm.reference.settings import RunSettings
from dualarm.tools import sensitivity

from .conftest import MODELS, ROOT


@pytest.mark.unit
def test_budget_follows_the_floor_with_its_limits():
    b = {"k": 3.0, "abs_min": {"x": 1e-9}, "ceiling": {"x": 1e-3}}
    assert floor.budget_of({"floor": 1e-6}, b, "x") == (3e-6, "3 x floor")
    assert floor.budget_of({"floor": 1e-12}, b, "x")[0] == 1e-9
    val, how = floor.budget_of({"floor": 1.0}, b, "x")
    assert val == 1e-3 and "cannot resolve" in how
    assert floor.budget_of({"floor": float("nan")}, b, "x")[0] == 1e-3


@pytest.mark.unit
def test_floor_terms_are_measured_per_run():
    t = np.arange(5) * 1e-3
    base = {"t": t, "x": np.zeros((5, 1))}
    runs = {
        "rust": base,
        "rust_half": {"t": t, "x": np.full((5, 1), 1e-9)},
        "mujoco": {"t": t, "x": np.full((5, 1), 4e-6)},
        "mujoco_half": {"t": t, "x": np.full((5, 1), 4e-6 + 2e-9)},
        "mujoco_stiff": {"t": t, "x": np.full((5, 1), 1e-6 + 2e-9)},
    }
    fl = floor.floor_of(runs, floor.Signal("x", "x", None, "m"))
    assert fl["diff"] == pytest.approx(4e-6)
    assert fl["step_rust"] == pytest.approx(1e-9)
    assert fl["step_mujoco"] == pytest.approx(2e-9)
    # tau^2 scaling: the error at tau is 4/3 of the tau vs tau/2 difference (3e-6)
    assert fl["connect"] == pytest.approx(4e-6)


@pytest.mark.e2e
def test_paper_l3_budgets_sit_at_most_10x_their_floor(suite_all):
    """Every L3 pads budget of the paper scenarios is at <= 10x the measured difference,
    and the reference's own step halving is < 1/10 of every budget (the session's one run of
    the suites: the README's ``--suite all``)."""
    paper = {Path(f).stem for f in suite.SUITES["paper"]}
    l3 = [
        c
        for c in suite_all["doc"]["checks"]
        if c["scenario"] in paper and c["name"].startswith("L3 pads") and c["floor"] is not None
    ]
    assert len(l3) == 10
    for c in l3:
        assert c["severity"] == "pass", c
        assert c["budget"] <= 10 * c["value"], (c["name"], c["scenario"], c["value"], c["budget"])
        assert c["floor"]["step_mujoco"] < 0.1 * c["budget"]


def _wrong_xml(tmp_path, edit):
    text = (ROOT / "mjcf" / "paper_pads.xml").read_text()
    new = edit(text)
    assert new != text
    p = tmp_path / "mine.xml"
    p.write_text(new)
    return p


def _validate_mjcf(tmp_path, scenario: str, xml) -> int:
    """``dualarm validate --scenario models/<scenario> --mjcf xml``: the exit code."""
    out = str(tmp_path / "r")
    argv = ["validate", "--scenario", str(MODELS / scenario), "--mjcf", str(xml), "--out", out]
    return main([*argv, "--quiet"])


@pytest.mark.e2e
def test_hand_edited_mjcf_fails_and_names_the_mass(tmp_path, capsys):
    """The Done-when case: the generated MJCF with the object 1 % heavier, given with
    --mjcf, exits 1 and names the object mass first on the console and in report.json."""
    xml = _wrong_xml(tmp_path, lambda t: t.replace('mass="2.0"', 'mass="2.02"', 1))
    rc = _validate_mjcf(tmp_path, "paper_rac.json", xml)
    assert rc == 1
    out = capsys.readouterr().out
    assert "SUSPECT paper L1: object mass: MuJoCo 2.02 kg vs model 2 kg (+1.00 %)" in out
    doc = json.loads((tmp_path / "r" / "report.json").read_text())
    levels = {g["level"]: g["ranked"][0] for g in doc["suspects"]}
    assert set(levels) >= {"L1", "L2", "L3"}
    for top in levels.values():
        assert top["parameter"] == "object mass"
        assert top["relative"] == pytest.approx(0.01, rel=0.02)


@pytest.mark.e2e
def test_unedited_generated_mjcf_passes(tmp_path):
    rc = _validate_mjcf(tmp_path, "paper_impedance.json", ROOT / "mjcf" / "paper_pads.xml")
    assert rc == 0


@pytest.mark.unit
@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda t: t.replace('"arm2_j3"', '"arm2_joint3"'), "arm2_j3: no such joint"),
        (
            lambda t: t.replace('name="object_y"', 'name="object_v"'),
            "object_y: no such joint",
        ),
        (lambda t: re.sub(r'<force name="pad1_force"[^>]*/>', "", t), "pad1_force: no such sensor"),
        (
            lambda t: t.replace('name="object_th" type="hinge"', 'name="object_th" type="slide"'),
            "object_th: joint type mjJNT_SLIDE, expected mjJNT_HINGE",
        ),
    ],
)
def test_mismatched_mjcf_is_a_named_error(tmp_path, edit, message, capsys):
    xml = _wrong_xml(tmp_path, edit)
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    with pytest.raises(ModelError, match=re.escape(message)):
        MujocoPlant(s, "pads", mjcf_file=xml)
    rc = _validate_mjcf(tmp_path, "paper_rac.json", xml)
    assert rc == 2
    assert message in capsys.readouterr().err


@pytest.mark.unit
def test_mjcf_that_does_not_compile_is_one_line_naming_the_file(tmp_path):
    xml = _wrong_xml(tmp_path, lambda t: t.replace('joint="arm2_j3"', 'joint="nope"'))
    with pytest.raises(ModelError) as e:
        MujocoPlant(dualarm.load_scenario(MODELS / "paper_rac.json"), "pads", mjcf_file=xml)
    msg = str(e.value)
    assert "\n" not in msg and str(xml) in msg and "nope" in msg


@pytest.mark.unit
def test_object_with_an_extra_dof_is_named(tmp_path):
    xml = _wrong_xml(
        tmp_path,
        lambda t: t.replace(
            '<joint name="object_th" type="hinge" axis="0 0 1"/>',
            '<joint name="object_th" type="hinge" axis="0 0 1"/>\n'
            '      <joint name="object_z" type="slide" axis="0 0 1"/>',
        ),
    )
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    with pytest.raises(ModelError, match="object: 4 DOF, expected 3"):
        MujocoPlant(s, "pads", mjcf_file=xml)


def _scenario_with(**contact):
    doc = json.loads((MODELS / "paper_rac.json").read_text())
    model = json.loads((MODELS / "paper.json").read_text())
    model["contact"].update(contact)
    doc["model"] = model
    return dualarm.scenario_from_json(json.dumps(doc), "stiff.json", MODELS)


@pytest.mark.e2e
def test_free_arms_have_no_loose_pads_with_stiff_springs():
    """K_stiff 1e5 and D_stiff 50 made the loose 10 g pad RK4-unstable (BADQACC, '2.69 rad');
    with the pads at rest the free-arms check passes at round-off."""
    s = _scenario_with(K_stiff=1e5, D_stiff=50.0)
    tol = suite.load_tolerances()
    checks = open_loop.l2_checks(s, tol["L2"], RunSettings.from_budgets(tol), 1.0)
    free = {c.name: c for c in checks if c.name.startswith("L2 free arms")}
    assert free["L2 free arms run completed"].value == 0.0
    assert free["L2 free arms joints"].severity == "pass"
    assert free["L2 free arms joints"].value < 1e-10


@pytest.mark.e2e
def test_a_mujoco_warning_in_the_open_loop_is_a_failed_check_not_a_crash():
    s = _scenario_with(K_stiff=1e9, D_stiff=1e8)
    tol = suite.load_tolerances()
    checks = open_loop.l2_checks(s, tol["L2"], RunSettings.from_budgets(tol), 1.0)
    done = {c.name: c for c in checks if c.name.endswith("run completed")}
    chain = done["L2 closed chain run completed"]
    assert chain.gating_failure and "mjWARN" in chain.detail


@pytest.mark.e2e
def test_sensitivity_catches_and_names_planted_errors_and_passes_a_zero_change():
    f = str(MODELS / "paper_rac.json")
    for cls, label, side in (
        ("object mass", "object mass", "mjcf"),
        ("K_stiff", "K_stiff", "rust"),
    ):
        case = sensitivity.run_case((f, cls, label, side, 1e-2))
        assert case["error"] is None
        assert case["caught"] and case["named_first"], case
        assert {"L1", "L3"} <= set(case["levels"])
        assert case["named"].get("L3") is True
    zero = sensitivity.run_case((f, "object mass", "object mass", "mjcf", 0.0))
    assert zero["error"] is None and not zero["caught"], zero


@pytest.mark.unit
def test_committed_sweeps_show_no_false_fail():
    """>= 200 random correct models (both controllers, every level): no gating failure."""
    total = 0
    for name in ("sweep", "sweep_impedance"):
        doc = json.loads((ROOT / "reports" / name / "sweep.json").read_text())
        assert not doc["interrupted"]
        assert not doc["samples_failed_to_run"]
        levels = {c["level"] for r in doc["results"] for c in r["checks"]}
        assert levels == {"L1", "L2", "L3", "L4"}
        bad = [
            (r["index"], c["name"])
            for r in doc["results"]
            for c in r["checks"]
            if c["gate"] and c["severity"] == "fail"
        ]
        assert not bad, (name, bad)
        total += doc["samples_done"]
    assert total >= 200


@pytest.mark.unit
def test_committed_sensitivity_meets_the_targets():
    doc = json.loads((ROOT / "reports" / "sensitivity" / "sensitivity.json").read_text())
    t = doc["targets"]
    assert t["all_caught_at_1pct"]
    assert t["inertial_at_0.1pct"]
    assert t["named_first_rate"] >= 0.9
