"""The rigid grasp from Python: the Rust plant and both controllers run it (three internal-force
components); MuJoCo's rigid pads (three springs per pad, welded to the tips) agree with it
within the L3 budgets of the measured floor, and a planted 1 % error is caught."""

import json

import numpy as np
import pytest

import dualarm
from dualarm.cli import main
from dualarm.gate.checks import load_tolerances
from dualarm.levels import closed_loop
from dualarm.reference import mujoco_plant as mp
from dualarm.reference.settings import RunSettings

from .conftest import ROOT

DATA = ROOT / "models"


@pytest.mark.unit
@pytest.mark.parametrize("name", ["paper_rigid_shear_rac", "paper_rigid_shear_impedance"])
def test_rigid_grasp_runs_on_the_rust_plant_with_three_components(name):
    tr = dualarm.simulate(DATA / f"{name}.json")
    assert tr.failure is None
    assert tr["F"].shape == (4000, 6) and tr["V_I"].shape == (4000, 3)
    np.testing.assert_allclose(tr["V_Id"][-1], [10.0, 2.0, 0.2])
    np.testing.assert_allclose(tr["V_I"][-1], [10.0, 2.0, 0.2], rtol=3e-2)
    assert tr["n_dot"].shape == (4000, 2)  # 4-link arms, m = 3: r = 1 per arm


@pytest.mark.unit
def test_the_rigid_trace_reads_back_from_csv(tmp_path):
    out = tmp_path / "t.csv"
    assert main(["simulate", str(DATA / "paper_rigid_rac.json"), "-o", str(out)]) == 0
    back = dualarm.outputs.trace.load(out)
    assert back["F"].shape == (4000, 6)
    assert back.units("F") == ["N", "N", "N m", "N", "N", "N m"]
    assert back.units("V_I") == ["N", "N", "N m"]
    header = out.read_text().splitlines()[0].split(",")
    assert "F[2] [N m]" in header and "V_I[2] [N m]" in header and "F[1] [N]" in header


@pytest.mark.unit
def test_the_contact_variant_refuses_the_rigid_grasp_by_name(tmp_path, capsys):
    scen = DATA / "paper_rigid_rac.json"
    out = tmp_path / "m.npz"
    args = ["simulate", str(scen), "--plant", "mujoco", "--variant", "contact", "-o", str(out)]
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and "rigid" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    args = ["validate", "--scenario", str(scen), "--variant", "contact"]
    assert main(args + ["--out", str(tmp_path / "r")]) == 2
    assert "contact variant" in capsys.readouterr().err and not (tmp_path / "r").exists()


@pytest.mark.e2e
def test_validate_runs_every_level_on_a_rigid_scenario(tmp_path):
    out = tmp_path / "r"
    assert main(["validate", "--scenario", "paper_rigid_shear_rac", "--out", str(out)]) == 0
    doc = json.loads((out / "report.json").read_text())
    levels = {c["level"] for c in doc["checks"]}
    assert levels == {"L1", "L2", "L3", "L4"}
    names = {c["name"] for c in doc["checks"]}
    assert "L1 pads pads.rigid_springs" in names and "L4 mujoco-pads V_I within 1%" in names
    assert not any("contact" in n for n in names)
    assert doc["artifacts"]["png"] == ["paper_rigid_shear_rac_pads.png"]


def _l3(name, model=None):
    s = dualarm.load_scenario(DATA / f"{name}.json")
    tol = load_tolerances()
    runs = closed_loop.runs(s, "pads", RunSettings.from_budgets(tol), model=model)
    return runs, closed_loop.l3_checks(s, "pads", runs, tol["L3"], 1.0, localize_failures=False)


@pytest.mark.e2e
@pytest.mark.parametrize(
    "name", ["paper_rigid_rac", "paper_rigid_shear_rac", "paper_rigid_shear_impedance"]
)
def test_mujoco_rigid_pads_agree_with_the_rust_plant_within_the_floor_budgets(name):
    runs, checks = _l3(name)
    assert runs["mujoco"]["F"].shape == (4000, 6)
    fails = [(c.name, c.value, c.budget) for c in checks if c.severity == "fail"]
    assert not fails, fails
    assert {c.name for c in checks} >= {"L3 pads V_I", "L3 pads object angle", "L3 pads torques"}


@pytest.mark.e2e
def test_a_tenth_of_a_percent_error_in_the_bending_stiffness_is_caught():
    # measured: 0.1 % fails V_I, joints and torques (3.7x, 13x, 9x their budgets); 0.01 %
    # reaches 1.04x at most (joints), 0.003 % 0.28x
    doc = json.loads((DATA / "paper_rigid.json").read_text())
    doc["contact"]["K_rot"] = 100.0 * 1.001  # the default K_stiff a^2, 0.1 % off in MuJoCo only
    wrong = dualarm.model_from_json(json.dumps(doc), "<planted>")
    _, checks = _l3("paper_rigid_shear_rac", model=wrong)
    failed = {c.name for c in checks if c.severity == "fail"}
    assert {"L3 pads V_I", "L3 pads torques"} <= failed, failed


@pytest.mark.e2e
def test_the_native_loop_is_the_python_loop_on_the_rigid_grasp():
    s = dualarm.load_scenario(DATA / "paper_rigid_shear_impedance.json")
    a = mp.run_mujoco(s, "pads", substeps=2, loop="python")
    b = mp.run_mujoco(s, "pads", substeps=2, loop="native")
    for k, v in a.items():
        if isinstance(v, np.ndarray):
            assert v.tobytes() == b[k].tobytes(), k
    assert a["failure"] is None and a["F"].shape == (4000, 6)


@pytest.mark.unit
def test_l1_covers_the_rigid_pads_and_names_a_wrong_bending_stiffness():
    from dualarm.suite import l1_checks

    tol = load_tolerances()["L1"]
    model = dualarm.load_model(DATA / "paper_rigid.json")
    checks = l1_checks(model, "pads", tol, 1.0)
    names = {c.name for c in checks}
    assert {"L1 pads arm1.tip_angle", "L1 pads pads.rigid_springs"} <= names
    assert all(c.severity == "pass" for c in checks), [
        c.name for c in checks if c.severity != "pass"
    ]
    doc = json.loads((DATA / "paper_rigid.json").read_text())
    doc["contact"]["K_rot"] = 100.0 * (1 + 1e-6)  # MuJoCo side only
    wrong = dualarm.model_from_json(json.dumps(doc), "<planted>")
    bad = {c.name: c for c in l1_checks(model, "pads", tol, 1.0, mujoco_model=wrong)}
    assert bad["L1 pads pads.rigid_springs"].severity == "fail"
    top = bad["L1 pads compiled parameters"].suspects[0]["parameter"]
    assert top.endswith("K_rot"), top


@pytest.mark.unit
def test_rigid_scenarios_and_samples_take_the_rigid_l4_defaults():
    from dualarm.levels import claims

    l4 = load_tolerances()["L4"]
    assert claims.budgets(l4, "paper_rigid_rac", rigid=True) is l4["default_rigid"]
    assert claims.budgets(l4, "paper_rigid_rac_sweep3_0007", rigid=True) is l4["default_rigid"]
    assert claims.budgets(l4, "paper_rac", rigid=False) is l4["paper_rac"]
    assert claims.budgets(l4, "paper_rac", rigid=False, user=True) is l4["default"]
    assert claims.budgets(l4, "mine", rigid=False) is l4["default"]
    # the rigid defaults differ from the point grasp's in the two null-motion claims only
    differ = {k for k in l4["default"] if l4["default"][k] != l4["default_rigid"][k]}
    assert differ == {"null_from", "w_advantage_min"}
