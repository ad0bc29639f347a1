"""The Rust controllers and plant from Python: same numbers as Rust's own runner, bad input."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import dualarm
from dualarm.errors import DimensionError, ModelError, NonFiniteError

from .conftest import MODELS

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def rac():
    return dualarm.load_scenario(MODELS / "paper_rac.json")


@pytest.fixture(scope="module")
def rac_trace(rac):
    return dualarm.simulate(rac)


def test_simulate_returns_the_documented_trace(rac, rac_trace):
    tr = rac_trace
    assert tr["failure"] is None
    n = rac.steps
    widths = {
        "q": 6,
        "qd": 6,
        "tau": 6,
        "phi": 3,
        "phi_dot": 3,
        "F": 4,
        "V_I": 1,
        "V_Id": 1,
        "delta": 2,
        "e": 3,
        "n_dot": 2,
        "n_dot_d": 2,
        "w": 2,
        "fallback": 2,
    }
    for k, w in widths.items():
        assert tr[k].shape == (n, w), k
    assert tr["t"].shape == (n,)
    np.testing.assert_allclose(np.diff(tr["t"]), rac.dt, rtol=1e-9)
    # the paper's figures (docs/equations.md)
    assert np.hypot(*tr["e"][-1, :2]) < 1e-5
    assert abs(tr["V_I"][-1, 0] - 10.0) < 1e-3
    assert tr["delta"].min() > 0
    assert np.all(tr["residual"] < 1e-9)


def test_python_loop_is_bit_identical_to_rust_runner(rac, rac_trace):
    ctrl = dualarm.Rac(rac, record=True)
    plant = dualarm.RustPlant(rac)
    for _ in range(rac.steps):
        st = plant.state()
        plant.step(ctrl.step(st["t"], st["x"], st["v"], st["F"])[0])
    tr = ctrl.trace()
    for k in ("q", "qd", "tau", "phi", "F", "V_I", "e", "n_dot", "w"):
        assert_array_equal(tr[k], rac_trace[k], err_msg=k)


def test_step_into_writes_the_same_torques(rac):
    a, b = dualarm.Controller(rac), dualarm.Controller(rac)
    plant = dualarm.RustPlant(rac)
    st = plant.state()
    out = np.zeros(6)
    tau, d = a.step(0.0, st["x"], st["v"], st["F"])
    b.step_into(0.0, st["x"], st["v"], st["F"], out)
    assert_array_equal(tau, out)
    for key, val in a.diagnostics().items():
        assert_array_equal(d[key], val, err_msg=key)
    assert d["V_I"][0] == pytest.approx(5.0, abs=1e-9)  # initial squeeze K delta_0
    assert d["fallback"] == [False, False]


def test_factories_check_the_controller_type(rac):
    with pytest.raises(ModelError, match="expected 'impedance'"):
        dualarm.Impedance(rac)
    assert dualarm.Impedance(MODELS / "paper_impedance.json").kind == "impedance"


@pytest.mark.parametrize("field", ["x", "v", "F"])
def test_nan_inputs_raise_and_produce_no_torque(rac, field):
    ctrl = dualarm.Controller(rac)
    st = dualarm.RustPlant(rac).state()
    args = {"x": st["x"].copy(), "v": st["v"].copy(), "F": st["F"].copy()}
    args[field][1] = np.nan
    with pytest.raises(NonFiniteError) as e:
        ctrl.step(0.0, args["x"], args["v"], args["F"])
    assert e.value.what.startswith(field)


def test_wrong_lengths_raise_dimension_error(rac):
    ctrl = dualarm.Controller(rac)
    with pytest.raises(DimensionError, match="expected 9 values, got 6"):
        ctrl.step(0.0, np.zeros(6), np.zeros(9), np.zeros(4))
    with pytest.raises(DimensionError):
        ctrl.step_into(0.0, np.zeros(9), np.zeros(9), np.zeros(4), np.zeros(5))


def test_unknown_controller_type_is_named(tmp_path):
    text = (MODELS / "paper_rac.json").read_text().replace('"type": "rac"', '"type": "pid"')
    p = tmp_path / "s.json"
    p.write_text(text)
    (tmp_path / "paper.json").write_text((MODELS / "paper.json").read_text())
    with pytest.raises(ModelError) as e:
        dualarm.load_scenario(p)
    assert e.value.path == "controller.type"
    assert e.value.value == '"pid"'


def test_scenario_missing_model_file_names_it(tmp_path):
    p = tmp_path / "s.json"
    p.write_text((MODELS / "paper_rac.json").read_text())
    with pytest.raises(ModelError, match="paper.json: cannot read"):
        dualarm.load_scenario(p)


@pytest.mark.parametrize(
    ("old", "new", "path"),
    [
        ('"V_Id": [10.0]', '"V_Id": [-1.0]', "force.V_Id[0]"),
        ('"t_end": 4.0', '"t_end": 40000.0', "t_end"),
        ('"dt": 0.001', '"dt": -0.001', "dt"),
        ('"duration": 2.0', '"duration": 0.0', "trajectory.duration"),
    ],
)
def test_bad_scenario_fields_are_named(tmp_path, old, new, path):
    text = (MODELS / "paper_rac.json").read_text()
    assert old in text
    p = tmp_path / "s.json"
    p.write_text(text.replace(old, new))
    (tmp_path / "paper.json").write_text((MODELS / "paper.json").read_text())
    with pytest.raises(ModelError) as e:
        dualarm.load_scenario(p)
    assert e.value.path == path
