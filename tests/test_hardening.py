"""Determinism, the near-singular scenario from Python, contact-variant events."""

import numpy as np
import pytest

import dualarm
from dualarm.reference.mujoco_plant import run_mujoco

from .conftest import MODELS


@pytest.mark.unit
def test_rust_runs_are_bit_identical():
    a = dualarm.simulate(MODELS / "paper_impedance.json")
    b = dualarm.simulate(MODELS / "paper_impedance.json")
    for k in ("q", "qd", "tau", "phi", "F", "V_I", "n_dot", "w"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.e2e
def test_mujoco_runs_are_bit_identical():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    a, b = run_mujoco(s, "pads"), run_mujoco(s, "pads")
    for k in ("q", "qd", "tau", "phi", "F", "V_I", "delta", "residual"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.e2e
def test_near_singular_scenario_reports_fallback_on_both_plants():
    s = dualarm.load_scenario(MODELS / "near_singular_rac.json")
    for tr in (dualarm.simulate(s), run_mujoco(s, "pads")):
        assert tr["failure"] is None
        assert tr["fallback"][:, 0].any() and not tr["fallback"][:, 1].any()
        assert np.all(np.isfinite(tr["tau"])) and np.abs(tr["tau"]).max() < 100.0
        assert tr["delta"].min() > 0.0


@pytest.mark.e2e
def test_contact_variant_reports_slip_before_it_diverges():
    s = dualarm.load_scenario(MODELS / "paper_impedance.json")
    tr = run_mujoco(s, "contact")
    assert tr["failure"] is not None and "diverged" in tr["failure"]
    slips = [e for e in tr["events"] if e["kind"] == "slip"]
    assert slips, tr["events"]
    t_fail = float(tr["failure"].split("t = ")[1].split(" s")[0])
    assert slips[0]["t_start"] < t_fail
    assert {e["contact"] for e in slips} <= {1, 2}
    ok = run_mujoco(dualarm.load_scenario(MODELS / "paper_rac.json"), "contact")
    assert ok["failure"] is None and ok["events"] == []
