"""The native coupled loop (``dualarm._core.mujoco_run``): the Python loop's trace bit for bit,
MuJoCo's own library, warnings and errors named, threads that change nothing."""

import importlib.util
import threading
from pathlib import Path

import mujoco
import numpy as np
import pytest

import dualarm
from dualarm import _core, parallel
from dualarm.levels.open_loop import torque_table
from dualarm.reference import mujoco_plant as mp
from dualarm.reference.settings import RunSettings
from dualarm.suite import SUITES

from .conftest import MODELS, ROOT, literal_rac

SUB = RunSettings.load().substeps
FACTOR = RunSettings.load().connect_factor


def _pd():
    path = ROOT / "examples" / "pd_controller.py"
    spec = importlib.util.spec_from_file_location("pd_controller", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.PDInternalForce


def assert_same_trace(a: dict, b: dict) -> None:
    """Every field equal to the bit (arrays: dtype, shape and bytes), ``loop_s`` aside."""
    assert set(a) == set(b)
    for k in a:
        if k == "loop_s":
            continue
        va, vb = a[k], b[k]
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.shape == vb.shape, k
            assert va.tobytes() == vb.tobytes(), k
        else:
            assert va == vb, k


SUITE_FILES = sorted({f for files in SUITES.values() for f in files})
# pads only: the rigid grasp and three arms have no contact run (and the three arms' native
# loop is the pair's code over every pad: its reference run is enough)
RIGID = {f for f in SUITE_FILES if "rigid" in f} | set(SUITES["three"])
RUNS = (
    [
        (name, variant, sub, scale)
        for name in sorted(set(SUITE_FILES) - RIGID)
        for variant, sub, scale in (
            ("pads", SUB, 1.0),  # the reference run
            ("pads", 2 * SUB, FACTOR),  # the floor's stiff-connect rerun
            ("contact", SUB, 1.0),  # the realism run (paper impedance on contact diverges)
        )
    ]
    + [(name, "pads", SUB, 1.0) for name in sorted(RIGID)]
    + [("near_singular_rac.json", "pads", 1, 1.0)]
)


@pytest.mark.e2e
@pytest.mark.parametrize("name, variant, sub, scale", RUNS)
def test_native_loop_is_the_python_loop_bit_for_bit(name, variant, sub, scale):
    s = dualarm.load_scenario(MODELS / name)
    kw = {"substeps": sub, "connect_scale": scale}
    py = mp.run_mujoco(s, variant, loop="python", **kw)
    nat = mp.run_mujoco(s, variant, loop="native", **kw)
    assert_same_trace(py, nat)
    assert len(nat["t"]) > 100


@pytest.mark.e2e
@pytest.mark.parametrize(
    "name, variant", [("paper_impedance.json", "pads"), ("paper_rac.json", "contact")]
)
def test_the_split_first_substep_is_mj_step_bit_for_bit(name, variant, monkeypatch):
    """Both loops split each period's first RK4 step (``first_substep``); with plain
    ``mj_step`` instead the trace is the same to the bit."""
    s = dualarm.load_scenario(MODELS / name)
    split = mp.run_mujoco(s, variant, substeps=2, loop="python")
    monkeypatch.setattr(mp, "can_split", lambda m: False)
    plain = mp.run_mujoco(s, variant, substeps=2, loop="python")
    assert_same_trace(split, plain)


@pytest.mark.e2e
def test_a_diverging_run_stops_at_the_same_row_with_the_same_words(tmp_path):
    s = dualarm.load_scenario(literal_rac(tmp_path))
    py = mp.run_mujoco(s, "pads", loop="python")
    nat = mp.run_mujoco(s, "pads", loop="native")
    assert_same_trace(py, nat)
    assert nat["failure"].startswith("diverged at t = ") and len(nat["t"]) < s.steps


@pytest.mark.e2e
def test_your_python_controller_runs_in_the_native_loop_bit_for_bit():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    pd = _pd()
    assert_same_trace(
        mp.run_mujoco(s, "pads", controller=pd, loop="python"),
        mp.run_mujoco(s, "pads", controller=pd, loop="native"),
    )


class NaNController:
    def __init__(self, scenario):
        self.n = sum(a.n for a in scenario.model.arms)

    def step(self, t, x, v, F):  # noqa: N803
        return np.full(self.n, np.nan if t > 0.0205 else 0.0)


class Interrupting(NaNController):
    def step(self, t, x, v, F):  # noqa: N803
        if t > 0.005:
            raise KeyboardInterrupt
        return np.zeros(self.n)


@pytest.mark.e2e
def test_a_controller_refusal_ends_both_loops_with_the_same_words():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    py = mp.run_mujoco(s, "pads", controller=NaNController, loop="python")
    nat = mp.run_mujoco(s, "pads", controller=NaNController, loop="native")
    assert_same_trace(py, nat)
    assert "controller at t = 0.0210 s" in nat["failure"] and "non-finite" in nat["failure"]


@pytest.mark.e2e
def test_ctrl_c_in_your_controller_interrupts_the_native_loop():
    with pytest.raises(KeyboardInterrupt):
        mp.run_mujoco(MODELS / "paper_rac.json", "pads", controller=Interrupting, loop="native")


@pytest.mark.e2e
def test_open_loop_replay_is_the_python_loop_bit_for_bit_and_names_a_warning():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    n = sum(a.n for a in s.model.arms)
    tau = torque_table(500, s.dt, n)
    tau[300:] *= 1e9  # an absurd torque: MuJoCo warns (bad acceleration) and resets
    out = {}
    for loop in ("python", "native"):
        p = mp.MujocoPlant(s, "pads", substeps=SUB)
        out[loop] = p.replay(tau, loop=loop)
    (xp, fp), (xn, fn) = out["python"], out["native"]
    assert xp.tobytes() == xn.tobytes() and xp.shape == xn.shape
    assert fp == fn and fn.startswith("MuJoCo warning mjWARN_"), fn
    assert "in control period" in fn and len(xn) < 500


@pytest.mark.e2e
def test_a_warning_in_the_closed_loop_is_named_alike():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")

    class Huge(NaNController):
        def step(self, t, x, v, F):  # noqa: N803
            return np.full(self.n, 1e12 if t > 0.05 else 0.0)

    py = mp.run_mujoco(s, "pads", controller=Huge, loop="python")
    nat = mp.run_mujoco(s, "pads", controller=Huge, loop="native")
    assert_same_trace(py, nat)
    assert nat["failure"].startswith("MuJoCo warning mjWARN_"), nat["failure"]


@pytest.mark.e2e
def test_a_mujoco_error_becomes_the_python_exception_not_an_exit():
    """A MuJoCo callback of the user's raising inside ``mj_step`` (installed mid-run by the
    controller): MuJoCo calls ``mju_error``; both loops raise the callback's own exception, and
    the process goes on."""

    def control(m, d):
        if d.time > 0.0105:
            raise ValueError("callback says no")

    class Installs(NaNController):
        def step(self, t, x, v, F):  # noqa: N803
            if t > 0.005:
                mujoco.set_mjcb_control(control)
            return np.zeros(self.n)

    for loop in ("python", "native"):
        try:
            with pytest.raises(ValueError, match="callback says no"):
                mp.run_mujoco(MODELS / "paper_rac.json", "pads", controller=Installs, loop=loop)
        finally:
            mujoco.set_mjcb_control(None)
    ok = mp.run_mujoco(MODELS / "paper_rac.json", "pads", loop="native")
    assert ok["failure"] is None


@pytest.mark.unit
def test_the_library_is_the_mujoco_package_s_own_and_its_version_is_checked(tmp_path):
    assert mp.NATIVE_UNAVAILABLE is None
    assert _core.header_version() == mujoco.mj_version()
    lib = next(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    assert _core.load_mujoco(lib) == mujoco.mj_version()
    # a library that is not the one loaded is refused, by name (nothing is loaded a second time)
    other = tmp_path / lib.name
    other.write_bytes(lib.read_bytes())
    with pytest.raises(ImportError, match="not loaded in this process"):
        _core.load_mujoco(other)
    maps = Path("/proc/self/maps").read_text()
    assert str(other) not in maps and str(lib.resolve()) in maps


@pytest.mark.e2e
def test_the_profiling_timer_is_cleared_only_during_native_runs():
    before = _core.profiling_timer_active()
    seen = []

    class Probe(NaNController):
        def step(self, t, x, v, F):  # noqa: N803
            if not seen:
                seen.append(_core.profiling_timer_active())
            return np.zeros(self.n)

    mp.run_mujoco(MODELS / "paper_rac.json", "pads", controller=Probe, loop="native")
    assert seen == [False]
    assert _core.profiling_timer_active() == before


@pytest.mark.e2e
def test_native_runs_in_threads_give_the_same_traces():
    s = dualarm.load_scenario(MODELS / "paper_impedance.json")
    jobs = [lambda sub=sub: mp.run_mujoco(s, "pads", substeps=sub) for sub in (1, 2, 1, 2)]
    serial = parallel.run_all(jobs, workers=1)
    threaded = parallel.run_all(jobs, workers=2)
    for a, b in zip(serial, threaded, strict=True):
        assert_same_trace(a, b)
    assert_same_trace(serial[0], serial[2])


@pytest.mark.e2e
def test_ctrl_c_in_the_main_thread_cancels_runs_in_worker_threads():
    """``dualarm._core.cancel`` stops every native run at its next poll."""
    s = dualarm.load_scenario(MODELS / "paper_impedance.json")
    err = []

    def long_run():
        try:
            mp.run_mujoco(s, "pads", substeps=64)
        except KeyboardInterrupt as e:
            err.append(e)

    th = threading.Thread(target=long_run)
    th.start()
    threading.Event().wait(0.3)
    _core.cancel(True)
    th.join(30)
    _core.cancel(False)
    assert not th.is_alive() and err


@pytest.mark.unit
def test_a_refused_layout_touches_nothing():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    p = mp.MujocoPlant(s, "pads")
    ctrl = _core.Controller(s, record=True)
    qpos = p.d.qpos.copy()
    bad = {**p.native_layout(), "qadr": [10_000] * (p.n + 3)}
    with pytest.raises(ValueError, match="qadr: index 10000 outside"):
        _core.mujoco_run(ctrl, p.m, p.d, bad, 10)
    assert np.array_equal(p.d.qpos, qpos) and len(ctrl.trace()["t"]) == 0
