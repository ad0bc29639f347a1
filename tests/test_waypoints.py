"""Waypoint paths (``trajectory.waypoints``), one spline for the plane and for space: the
shipped waypoint scenarios pass on both plants; the planar path passes each waypoint at its
time, without stopping there, continuous in acceleration, at rest at both ends; a waypoint out
of order or beside the shorthand is refused naming its key (the 3-D path's continuity and
rotation rates: the core's tests)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dualarm import load_scenario

from .conftest import MODELS, one_line_2

PLANAR = MODELS / "paper_rac_waypoints.json"
SPATIAL = MODELS / "scenes" / "two_pandas_box_rigid_rac_waypoints.json"


def _reference(s, t):
    refs = [s.object_reference(float(x)) for x in t]
    return (np.array([r[i] for r in refs]) for i in range(3))


@pytest.mark.unit
def test_planar_path_passes_its_waypoints_smoothly():
    s = load_scenario(str(PLANAR))
    traj = json.loads(PLANAR.read_text())["trajectory"]
    for w in traj["waypoints"]:
        pose, vel, _ = s.object_reference(w["t"])
        np.testing.assert_allclose(pose, w["pose"], rtol=0, atol=1e-15)
        if w is not traj["waypoints"][-1]:  # it passes, it does not stop there
            assert np.abs(vel).max() > 1e-3, (w, vel)
    np.testing.assert_array_equal(s.goal, traj["waypoints"][-1]["pose"])
    # value, rate and acceleration meet across every waypoint (both sides 1 ns away)
    for w in traj["waypoints"][:-1]:
        left, right = (list(_reference(s, [w["t"] + d]))[2] for d in (-1e-9, 1e-9))
        np.testing.assert_allclose(left, right, rtol=0, atol=1e-5)
    # the rates are the derivatives of what they rate: central differences on a 0.1 ms grid,
    # away from the knots (where the jerk changes, a difference across one is off by h jerk)
    t = np.arange(0.0, 4.2, 1e-4)
    pose, vel, acc = _reference(s, t)
    knots = [0.0] + [w["t"] for w in traj["waypoints"]]
    away = np.min(np.abs(t[:, None] - np.array(knots)[None, :]), axis=1) > 2.5e-4
    away[[0, -1]] = False
    fd_v, fd_a = np.gradient(pose, t, axis=0), np.gradient(vel, t, axis=0)
    np.testing.assert_allclose(fd_v[away], vel[away], rtol=0, atol=1e-8)
    np.testing.assert_allclose(fd_a[away], acc[away], rtol=0, atol=1e-7)
    # at rest at the start and held from the last waypoint on
    for x in (0.0, 4.0, 5.0):
        _, v, a = s.object_reference(x)
        np.testing.assert_array_equal(np.r_[v, a], 0.0)


def _write(tmp_path, src, edit):
    doc = json.loads(src.read_text())
    edit(doc["trajectory"])
    if "model" in doc:
        doc["model"] = str(src.parent / doc["model"])
    else:
        doc["scene"] = str(src.parent / doc["scene"])
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc))
    return str(f)


def _swap(traj):
    traj["waypoints"][1]["t"] = traj["waypoints"][0]["t"]


@pytest.mark.unit
@pytest.mark.parametrize("src", [PLANAR, SPATIAL], ids=["planar", "3-D"])
def test_waypoints_out_of_order_or_beside_the_shorthand_are_refused(tmp_path, capsys, src):
    bad = _write(tmp_path, src, _swap)
    one_line_2(
        ["validate", "--scenario", bad], capsys, "bad.json", "trajectory.waypoints[1].t", "increase"
    )
    key = "goal" if src == PLANAR else "end"
    bad = _write(tmp_path, src, lambda tr: tr.update({key: tr["waypoints"][-1].get("pose", 3.5)}))
    one_line_2(["validate", "--scenario", bad], capsys, "bad.json", "trajectory", "shorthand")


@pytest.mark.e2e
@pytest.mark.parametrize("src", [PLANAR, SPATIAL], ids=["planar", "3-D"])
def test_shipped_waypoint_scenarios_pass_on_both_plants(tmp_path, src):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dualarm",
            "validate",
            "--scenario",
            str(src),
            "--out",
            str(tmp_path / "r"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    checks = json.loads((tmp_path / "r" / "report.json").read_text())
    text = json.dumps(checks)
    for plant in ("L4 rust", "L4 mujoco"):
        assert plant in text
    assert "0 warn, 0 fail;" in r.stdout, r.stdout[-2000:]


@pytest.mark.unit
def test_sweep_samples_of_a_waypoint_scenario_keep_its_path():
    # the planar sweep scales every waypoint's move and time as it scales the shorthand's
    from dualarm._core import scenario_from_json
    from dualarm.tools.sweep import load_ranges, sample_documents

    base = json.loads(PLANAR.read_text())
    model = json.loads((PLANAR.parent / base["model"]).read_text())
    lo, hi = load_ranges()["duration"]
    for i in range(5):
        doc, params = sample_documents(base, model, load_ranges(), 7, i)
        s = scenario_from_json(json.dumps(doc), "sample")
        w = doc["trajectory"]["waypoints"]
        assert len(w) == 3 and lo <= w[-1]["t"] <= hi and w[-1]["t"] == params["duration_s"]
        start = np.array(model["grasp"]["object_pose"])
        moved = start + params["amplitude"] * (
            np.array(base["trajectory"]["waypoints"][0]["pose"]) - start
        )
        np.testing.assert_allclose(s.object_reference(w[0]["t"])[0], moved, rtol=0, atol=1e-15)


@pytest.mark.unit
def test_scene_sweep_samples_of_a_waypoint_scenario_move_each_waypoint():
    from dualarm.spatial import scene3d, scene_sweep

    doc = json.loads(SPATIAL.read_text())
    sc = scene3d.load_scene(SPATIAL.parent / doc["scene"])
    _, text, changes = scene_sweep.sample(sc, doc, seed=3, index=1)
    got = json.loads(text)["trajectory"]
    assert "lift" not in got and len(got["waypoints"]) == 3
    for w, w0 in zip(got["waypoints"], doc["trajectory"]["waypoints"], strict=True):
        assert w["t"] == w0["t"]
        assert 0 < np.abs(np.subtract(w["lift"], w0["lift"])).max() <= 0.1
        assert 0 < np.abs(np.subtract(w["turn"], w0["turn"])).max() <= 0.3
    assert changes["trajectory"] == got
