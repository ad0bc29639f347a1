"""The rigid grasp from Python: the Rust plant and both controllers run it (three internal-force
components); the MuJoCo side refuses it by name until its rigid variant exists."""

import numpy as np
import pytest

import dualarm
from dualarm.cli import main

from .conftest import ROOT

DATA = ROOT / "rust_core" / "tests" / "data"


@pytest.mark.parametrize("name", ["paper_rigid_shear_rac", "paper_rigid_shear_impedance"])
def test_rigid_grasp_runs_on_the_rust_plant_with_three_components(name):
    tr = dualarm.simulate(DATA / f"{name}.json")
    assert tr.failure is None
    assert tr["F"].shape == (4000, 6) and tr["V_I"].shape == (4000, 3)
    np.testing.assert_allclose(tr["V_Id"][-1], [10.0, 2.0, 0.2])
    np.testing.assert_allclose(tr["V_I"][-1], [10.0, 2.0, 0.2], rtol=3e-2)
    assert tr["n_dot"].shape == (4000, 2)  # 4-link arms, m = 3: r = 1 per arm


def test_the_rigid_trace_reads_back_from_csv(tmp_path):
    out = tmp_path / "t.csv"
    assert main(["simulate", str(DATA / "paper_rigid_rac.json"), "-o", str(out)]) == 0
    back = dualarm.trace.load(out)
    assert back["F"].shape == (4000, 6)
    assert back.units("F") == ["N", "N", "N m", "N", "N", "N m"]
    assert back.units("V_I") == ["N", "N", "N m"]
    header = out.read_text().splitlines()[0].split(",")
    assert "F[2] [N m]" in header and "V_I[2] [N m]" in header and "F[1] [N]" in header


def test_mujoco_refuses_the_rigid_grasp_by_name(tmp_path, capsys):
    scen = DATA / "paper_rigid_rac.json"
    code = main(["simulate", str(scen), "--plant", "mujoco", "-o", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err
    assert code == 2 and "rigid" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.npz").exists()
