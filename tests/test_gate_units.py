"""The gate's pieces on small constructed inputs, without a run: the floor and the budgets
(:mod:`dualarm.gate.floor`), the suspects' ranking (:mod:`dualarm.gate.localize`), the claims'
helpers
(:mod:`dualarm.levels.claims`) and a check's severities (:mod:`dualarm.gate.checks`). Each
assertion is
one a wrong sign, factor or comparison would break."""

import numpy as np
import pytest

from dualarm.gate import floor, localize
from dualarm.gate.checks import Check, ratio, scaled, summary
from dualarm.levels import claims
from dualarm.reference.settings import RunSettings

pytestmark = pytest.mark.unit

T = np.linspace(0.0, 1.0, 11)
SIG = floor.Signal("object position", "x", slice(0, 2), "m")
LATE = floor.Signal("object position", "x", slice(0, 2), "m", t_from=0.5)
SETTINGS = {
    "k": 3.0,
    "converged": 0.1,
    "abs_min": {"object_position": 1e-9},
    "ceiling": {"object_position": 1e-3},
}


def _tr(x, failure=None):
    return {"t": T, "x": np.asarray(x, float), "failure": failure}


def _runs(diff, step_rust, step_mujoco, stiff=None):
    base = np.zeros((11, 3))
    bump = np.zeros((11, 3))
    bump[7, 1] = 1.0  # one sample at t = 0.7 s, column 1 (column 2 is outside the signal)
    far = np.zeros((11, 3))
    far[:, 2] = 5.0
    runs = {
        "rust": _tr(base + far),
        "mujoco": _tr(base + diff * bump),
        "rust_half": _tr(base + step_rust * bump),
        "mujoco_half": _tr(base + diff * bump + step_mujoco * bump),
    }
    if stiff is not None:
        runs["mujoco_stiff"] = _tr(base + (diff + step_mujoco + stiff) * bump)
    return runs


def test_the_floor_is_the_sum_of_the_reruns_with_richardson_for_the_connect():
    fl = floor.floor_of(_runs(4e-6, 1e-7, 2e-7, stiff=3e-7), SIG)
    assert fl["diff"] == pytest.approx(4e-6)  # column 2 (5.0 apart) is not the signal's
    assert fl["step_rust"] == pytest.approx(1e-7)
    assert fl["step_mujoco"] == pytest.approx(2e-7)
    assert fl["connect"] == pytest.approx(4.0 / 3.0 * 3e-7)
    assert fl["floor"] == pytest.approx(1e-7 + 2e-7 + 4e-7)
    # no stiff rerun (the contact variant): no connect term
    assert floor.floor_of(_runs(4e-6, 1e-7, 2e-7), SIG)["connect"] == 0.0
    # a window that starts after the bump sees nothing of it
    assert floor.floor_of(_runs(4e-6, 1e-7, 2e-7), floor.Signal("p", "x", slice(0, 2), "m", 0.8))[
        "diff"
    ] == pytest.approx(0.0)


def test_the_budget_is_k_floor_between_abs_min_and_the_ceiling():
    b = floor.budget_of({"floor": 1e-6}, SETTINGS, "object_position")
    assert b == (pytest.approx(3e-6), "3 x floor")
    assert floor.budget_of({"floor": 1e-12}, SETTINGS, "object_position") == (1e-9, "abs_min")
    hi, how = floor.budget_of({"floor": 1.0}, SETTINGS, "object_position")
    assert hi == 1e-3 and how.startswith("ceiling")
    hi, how = floor.budget_of({"floor": float("nan")}, SETTINGS, "object_position")
    assert hi == 1e-3 and "not measurable" in how


def test_floor_checks_pass_at_the_floor_and_fail_above_k_times_it():
    ok = floor.floor_checks("L3", "L3", "s", [SIG], _runs(6e-7, 2.8e-7, 2e-8), SETTINGS, 1.0)
    assert [c.severity for c in ok] == ["pass", "pass"]  # 6e-7 <= 3 x 3e-7
    assert ok[0].budget == pytest.approx(9e-7)
    bad = floor.floor_checks("L3", "L3", "s", [SIG], _runs(2e-6, 2.8e-7, 2e-8), SETTINGS, 1.0)
    assert bad[0].severity == "fail"  # 2e-6 > 2 x 9e-7
    # a reference whose own step-halving is a third of the budget is not converged
    loose = floor.floor_checks("L3", "L3", "s", [SIG], _runs(1e-7, 1e-9, 2e-4), SETTINGS, 1.0)
    assert loose[1].name == "L3 reference converged" and loose[1].severity == "fail"
    # the scale multiplies every budget once
    scaled = floor.floor_checks("L3", "L3", "s", [SIG], _runs(2e-6, 2.8e-7, 2e-8), SETTINGS, 3.0)
    assert scaled[0].budget == pytest.approx(2.7e-6) and scaled[0].severity == "pass"


def test_a_window_after_the_run_is_not_applicable_never_a_pass():
    checks = floor.floor_checks(
        "L3", "L3", "s", [LATE], _runs(1.0, 0.0, 0.0), SETTINGS, 1.0, t_end=0.4
    )
    assert [c.severity for c in checks] == ["na", "na"]
    assert "before the window after 0.5 s" in checks[0].na
    assert summary(checks)["gate"]["pass"] == 0


def test_a_run_that_stopped_fails_its_completed_check_naming_it():
    runs = _runs(0.0, 0.0, 0.0)
    runs["mujoco"] = {"t": T[:6], "x": np.zeros((6, 3)), "failure": "MuJoCo warning at 0.5 s"}
    c = floor.completed_check("L3", "L3", "s", runs, 11)
    assert c.severity == "fail" and "mujoco: MuJoCo warning at 0.5 s" in c.detail
    assert floor.completed_check("L3", "L3", "s", _runs(0.0, 0.0, 0.0), 11).severity == "pass"


def test_the_suspects_rank_the_parameter_whose_column_explains_the_difference():
    params = [
        localize.Param("arm1 link1 mass", ("a",), 2.0, "kg", 2.0),
        localize.Param("object mass", ("b",), 1.0, "kg", 1.0),
    ]
    s_mass = np.array([1.0, 2.0, 0.0, -1.0])
    s_obj = np.array([0.0, 1.0, 1.0, 1.0])
    r = 0.003 * s_obj + 1e-6 * np.array([1.0, -1.0, 1.0, 0.0])  # object mass + noise
    ranked = localize.rank(r, {"arm1 link1 mass": s_mass, "object mass": s_obj}, params)
    assert [d["parameter"] for d in ranked] == ["object mass", "arm1 link1 mass"]
    first = ranked[0]
    assert first["explained"] > 0.999 and first["relative"] == pytest.approx(0.003, rel=1e-3)
    assert first["mujoco"] == pytest.approx(1.003, rel=1e-6)
    # the opposite difference: the estimate below the model's value
    assert localize.rank(-r, {"object mass": s_obj}, params)[0]["relative"] < 0
    # a column of the wrong length or zero explains nothing
    assert (
        localize.rank(r, {"object mass": np.zeros(4), "arm1 link1 mass": s_mass[:3]}, params) == []
    )


def test_the_claims_helpers():
    # the relative internal-force error: compression and shear by |V_Id,0|, bending by a |V_Id,0|
    tr = {
        "t": np.zeros(2),
        "V_I": np.array([[10.1, 0.0, 0.0], [10.0, 0.2, 0.03]]),
        "V_Id": np.array([[10.0, 0.0, 0.0], [10.0, 0.0, 0.0]]),
    }
    np.testing.assert_allclose(claims.v_i_error(tr, half_length=0.1), [0.01, 0.03])
    # w's step-halving noise; NaN (the claim then fails) when a run did not complete
    a = {"t": np.zeros(3), "w": np.array([[1.0, 2.0]] * 3), "failure": None}
    b = {"t": np.zeros(3), "w": np.array([[1.0, 2.02]] * 3), "failure": None}
    assert claims.w_noise(a, b) == pytest.approx(0.01)
    assert np.isnan(claims.w_noise(a, None))
    assert np.isnan(claims.w_noise(a, {**b, "failure": "diverged"}))
    l4 = {"default": {"x": 1}, "default_rigid": {"x": 2}, "paper_rac": {"x": 3}}
    assert claims.budgets(l4, "paper_rac", False) == {"x": 3}
    assert claims.budgets(l4, "paper_rac", False, user=True) == {"x": 1}
    assert claims.budgets(l4, "other", True) == {"x": 2}


def test_the_tolerance_scale_loosens_both_kinds_of_bound():
    assert scaled(2.0, 3.0) == 6.0 and scaled(2.0, 3.0, "max") == 6.0
    assert scaled(0.3, 3.0, "min") == pytest.approx(0.1)  # a lower bound comes down
    # a negative lower bound (a small loss allowed) allows more loss, not less (it used to
    # be divided: --tol-scale 2 tightened it)
    assert scaled(-5e-3, 2.0, "min") == pytest.approx(-1e-2)


def test_check_severities_and_ratios():
    assert Check("c", "L3", 1.0, 1.0).severity == "pass"
    assert Check("c", "L3", 1.5, 1.0).severity == "warn"
    assert Check("c", "L3", 2.5, 1.0).severity == "fail"
    assert Check("c", "L3", float("nan"), 1.0).severity == "fail"
    assert Check("c", "L4", 0.6, 1.0, kind="min").severity == "warn"
    assert Check("c", "L4", 0.4, 1.0, kind="min").severity == "fail"
    assert Check("c", "L4", -0.004, -5e-3, kind="min").severity == "pass"
    assert Check("c", "L4", -0.02, -5e-3, kind="min").severity == "fail"
    assert ratio(Check("c", "L3", 3.0, 2.0)) == 1.5
    assert ratio(Check("c", "L4", 0.5, 1.0, kind="min")) == 2.0
    na = Check.not_applicable("c", "L4", 1.0, "1", "s", "kappa = 0")
    assert na.severity == "na" and np.isnan(ratio(na)) and not na.gating_failure
    realism = Check("c", "L3", 9.0, 1.0, gate=False)
    assert realism.severity == "fail" and not realism.gating_failure
    s = summary([realism, Check("d", "L3", 0.5, 1.0)])
    assert s["verdict"] == "pass" and s["realism"]["fail"] == 1 and s["gate"]["pass"] == 1


def test_the_suspects_cover_the_rigid_grasp_s_springs_and_name_them():
    # every parameter of a rigid model's file is a suspect (the point grasp has no shear or
    # rotational spring); a 1 % stiffer K_rot on the plant side is named first by L2's
    # closed-chain comparison (the Rust plant standing in for MuJoCo)
    import dualarm
    from dualarm.gate.localize import parameters, perturbed, suspects
    from dualarm.levels import open_loop

    from .conftest import MODELS

    rigid = dualarm.load_scenario(MODELS / "paper_rigid_rac.json")
    point = dualarm.load_scenario(MODELS / "paper_rac.json")
    extra = {"K_shear", "D_shear", "K_rot", "D_rot", "pad inertia"}
    assert extra <= {p.label for p in parameters(rigid.model)}
    assert not extra & {p.label for p in parameters(point.model)}
    ref = RunSettings(substeps=8, connect_factor=0.5, max_substeps=8)
    runs = open_loop.chain_runs(rigid, 0.2, ref)
    k_rot = next(p for p in parameters(rigid.model) if p.label == "K_rot")
    wrong = runs["rerun"](perturbed(rigid.model, k_rot, 0.01 * k_rot.value))
    budgets = {"joints": 1e-9, "object position": 1e-9, "object angle": 1e-9}
    ranked = suspects(rigid, runs["rust"], wrong, open_loop.CHAIN_SIGNALS, budgets, runs["rerun"])
    assert ranked[0]["parameter"] == "K_rot", ranked
    assert ranked[0]["relative"] == pytest.approx(0.01, rel=0.05)


def test_the_object_says_its_grasp_s_sizes():
    # the harness asks these instead of restating the dimensions from the grasp's name
    import dualarm

    from .conftest import MODELS

    point = dualarm.load_model(MODELS / "paper.json").object
    rigid = dualarm.load_model(MODELS / "paper_rigid.json").object
    assert (point.rigid, point.task_dim, point.n_internal) == (False, 2, 1)
    assert (rigid.rigid, rigid.task_dim, rigid.n_internal) == (True, 3, 3)
    for o in (point, rigid):
        assert o.grasp_matrix(0.3).shape == (3, 2 * o.task_dim)
        assert o.internal_basis(0.3).shape == (2 * o.task_dim, o.n_internal)


def test_a_perturbation_moves_one_number_of_the_model_and_nothing_else():
    # the suspects' and the planted errors' perturbation is a typed call into the core: the
    # number at the parameter's file path moves, every other number stays; the loader's rule
    # holds (a mass must stay positive) and a refused call changes nothing
    import dualarm
    from dualarm.gate.localize import parameters, perturbed

    from .conftest import MODELS

    s = dualarm.load_scenario(MODELS / "paper_rigid_rac.json")
    params = parameters(s.model)
    for p in params:
        w = perturbed(s.model, p, 0.25 * max(abs(p.value), 1.0))
        moved = [q.label for q in params if w.value_at(q.path) != s.model.value_at(q.path)]
        assert moved == [p.label], (p.label, moved)
        assert w.value_at(p.path) == p.value + 0.25 * max(abs(p.value), 1.0)
    mass = next(p for p in params if p.label == "arm 1 link 1 mass")
    with pytest.raises(dualarm.ModelError, match=r"arms\[0\]\.masses\[0\].*positive"):
        perturbed(s.model, mass, -2 * mass.value)
    assert s.model.value_at(mass.path) == mass.value
    with pytest.raises(ValueError, match="not a number of the model file"):
        s.model.with_value(("object", "colour"), 1.0)
    # the scenario on a perturbed model: the controller's model moves, nothing else
    w = perturbed(s.model, mass, 1.0)
    sw = s.with_model(w, "<heavier>")
    assert sw.model.value_at(mass.path) == mass.value + 1.0 and sw.file == "<heavier>"
    assert (sw.name, sw.dt, sw.steps) == (s.name, s.dt, s.steps)
    point = dualarm.load_scenario(MODELS / "paper_rac.json")
    with pytest.raises(dualarm.ModelError, match="grasp and link counts"):
        s.with_model(point.model)


@pytest.mark.unit
def test_a_3d_comparison_fails_a_difference_over_a_zero_floor_and_passes_within_4x():
    """``weld_checks`` (L2 and L3 in 3-D): not applicable only where nothing moved at all; a
    difference the reruns cannot explain (zero floor) fails; otherwise 4 x the floor."""
    from dualarm.gate.floor import WELD_K, weld_checks

    zero = {"still": 0.0, "offset": 0.0, "near": 1e-9, "far": 1e-9}
    runs = {
        "diff": {"still": 0.0, "offset": 1e-12, "near": 3.9e-9, "far": 4.1e-9},
        "step_rust": zero,
        "step_mujoco": {**zero, "near": 0.0, "far": 0.0},
        "weld": {**zero, "near": 0.0, "far": 0.0},
    }
    units = dict.fromkeys(runs["diff"], "rad")
    by = {c.name: c for c in weld_checks("L3", "L3", "the run", runs, units, "s")}
    assert by["L3 still"].severity == "na"
    assert by["L3 offset"].severity == "fail" and by["L3 offset"].budget == 0.0
    assert by["L3 near"].severity == "pass" and by["L3 near"].budget == WELD_K * 1e-9
    assert by["L3 far"].severity != "pass"
    assert by["L3 near"].floor == {"step_rust": 1e-9, "step_mujoco": 0.0, "weld": 0.0}
