"""Hostile input and failing machines: exit codes that mean one thing each, no litter, state
never corrupted by a refused call, input edge cases."""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import numpy.ma as ma
import pytest

import dualarm
from dualarm.cli import main
from dualarm.errors import DimensionError, ModelError, NonFiniteError, RangeError
from dualarm.reference import mjcf

from .conftest import MODELS, short_scenario, sigint_default, signal_after_progress

PAPER = json.loads((MODELS / "paper.json").read_text())
SCEN = json.loads((MODELS / "paper_rac.json").read_text())


def _litter(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# -- exit codes: environment errors are 2 with one line, never 1 with a traceback ------------


@pytest.mark.unit
def test_output_under_a_regular_file_is_exit_2_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv in (
        [
            "validate",
            "--variant",
            "pads",
            "--scenario",
            str(MODELS / "paper_rac.json"),
            "--out",
            str(blocker / "r"),
            "--quiet",
        ],
        ["simulate", str(MODELS / "paper_rac.json"), "-o", str(blocker / "t.npz")],
        ["mjcf", str(MODELS / "paper.json"), "-o", str(blocker / "m.xml")],
        ["schema", "model", "-o", str(blocker / "s.json")],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and str(blocker) in err and "Traceback" not in err, err
    assert _litter(tmp_path) == []


@pytest.mark.unit
def test_a_directory_given_as_output_file_is_exit_2_and_no_temp_is_left(tmp_path, capsys):
    d = tmp_path / "dir.npz"
    d.mkdir()
    assert main(["simulate", str(MODELS / "paper_rac.json"), "-o", str(d)]) == 2
    assert "Is a directory" in capsys.readouterr().err
    assert main(["mjcf", str(MODELS / "paper.json"), "-o", str(tmp_path)]) == 2
    assert _litter(tmp_path) == []


@pytest.mark.e2e
def test_sigterm_during_validate_leaves_nothing_and_exits_130(tmp_path):
    out = tmp_path / "r"
    argv = ["validate", "--scenario", str(short_scenario(tmp_path, 1.0)), "--out", str(out)]
    p = subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=sigint_default,
    )
    _, rc, _, err, _ = signal_after_progress(p, signal.SIGTERM, r"\[run\] ")  # runs under way
    assert rc == 130, err
    assert "terminated" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["short.json"]


@pytest.mark.e2e
def test_out_never_replaces_a_folder_of_the_users_own(tmp_path, capsys):
    """--out refuses a non-empty folder that is not a dualarm output of the same kind, before
    any work, and leaves it exactly as it was; an empty folder or an old report is fine."""
    mine = tmp_path / "mine"
    (mine / "data").mkdir(parents=True)
    (mine / "notes.txt").write_text("keep me")
    (mine / "data" / "important.csv").write_text("1,2,3")
    short = short_scenario(tmp_path, 0.1)
    argv = ["--scenario", str(short), "--variant", "pads", "--quiet"]
    assert main(["validate", *argv, "--out", str(mine)]) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert (mine / "notes.txt").read_text() == "keep me"
    assert (mine / "data" / "important.csv").read_text() == "1,2,3"
    assert main(["sweep", str(short), "--samples", "1", "--out", str(mine)]) == 2
    assert main(["sensitivity", "--out", str(mine), "--classes", "K_stiff"]) == 2
    assert sorted(p.name for p in mine.rglob("*")) == ["data", "important.csv", "notes.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    # the short run fails the paper's L4 claims (exit 1: a verdict, written), never 2 (refused)
    assert main(["validate", *argv, "--out", str(empty)]) == 1
    assert main(["validate", *argv, "--out", str(empty)]) == 1  # replaces its own report
    assert (empty / "report.json").exists()
    assert _litter(tmp_path) == []


# -- refused calls leave state untouched -----------------------------------------------------


def _meas(s):
    q, phi = s.initial_state()
    x = np.concatenate([q, phi])
    return x, np.zeros_like(x), dualarm.RustPlant(s).state()["F"]


@pytest.mark.unit
@pytest.mark.parametrize("name", ["paper_rac.json", "paper_impedance.json"])
def test_refused_steps_leave_the_controller_as_a_fresh_one(name):
    s = dualarm.load_scenario(MODELS / name)
    x, v, f = _meas(s)
    used, fresh = dualarm.Controller(s), dualarm.Controller(s)
    with pytest.raises(RangeError):
        used.step(0.0, x, v, np.full(4, 1e300))  # finite, would overflow the torques
    glitch = x.copy()
    glitch[-3] = 1e6  # a 1e6 m sensor glitch
    with pytest.raises(RangeError, match="beyond the plausible bound"):
        used.step(0.0, glitch, v, f)
    a, _ = used.step(0.0, x, v, f)
    b, _ = fresh.step(0.0, x, v, f)
    np.testing.assert_array_equal(a, b)


@pytest.mark.unit
def test_refused_plant_step_leaves_the_plant_as_it_was():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    used, fresh = dualarm.RustPlant(s), dualarm.RustPlant(s)
    before = used.state()
    for bad in (np.full(6, np.nan), np.full(6, 1e300)):
        with pytest.raises(dualarm.DualArmError):
            used.step(bad)
    after = used.state()
    np.testing.assert_array_equal(before["x"], after["x"])
    used.step(np.full(6, 0.2))
    fresh.step(np.full(6, 0.2))
    np.testing.assert_array_equal(used.state()["x"], fresh.state()["x"])


# -- arguments are checked, never coerced or turned into NaN ---------------------------------


@pytest.mark.unit
def test_overflowing_finite_arguments_are_refused_not_nan(paper_model):
    arm = paper_model.arms[0]
    with pytest.raises(RangeError):
        arm.tip([1e308, 0.0, 0.0])
    with pytest.raises(RangeError):
        arm.bias([0.1, 0.2, 0.3], [1e200, 0.0, 0.0])
    assert np.all(np.isfinite(arm.tip([999.0, 0.0, 0.0])))


@pytest.mark.unit
@pytest.mark.parametrize(
    "call",
    [
        lambda m: m.arms[0].mass_matrix([0.1, 0.2, 0.3], float("nan")),
        lambda m: m.arms[0].bias([0.1, 0.2, 0.3], [0, 0, 0], float("inf")),
        lambda m: m.object.grasp_matrix(float("nan")),
        lambda m: m.object.internal_basis(float("inf")),
        lambda m: m.object.contact_jacobian_dot(0.1, float("nan")),
        lambda m: m.object.contact_points([0, 0, 0], float("nan")),
        lambda m: m.object.contact_normals(float("nan")),
        lambda m: dualarm.load_scenario(MODELS / "paper_rac.json").object_reference(float("inf")),
    ],
)
def test_non_finite_scalars_are_refused(paper_model, call):
    with pytest.raises(NonFiniteError):
        call(paper_model)


@pytest.mark.unit
@pytest.mark.parametrize(
    "q",
    [
        np.array([True, False, True]),
        np.array([0.1 + 1j, 0.2, 0.3]),
        ma.masked_array([0.1, 0.2, 0.3], mask=[0, 1, 0]),
        [True, 0.2, 0.3],
        (0.1, 0.2j, 0.3),
    ],
    ids=["bool array", "complex array", "masked array", "bool in list", "complex in tuple"],
)
def test_bool_complex_and_masked_arrays_are_refused(paper_model, q):
    with pytest.raises(DimensionError, match="expected real numbers"):
        paper_model.arms[0].tip(q)


@pytest.mark.unit
def test_integer_arrays_and_lists_still_work(paper_model):
    a = paper_model.arms[0].tip(np.array([0, 1, 2]))
    b = paper_model.arms[0].tip([0.0, 1.0, 2.0])
    np.testing.assert_array_equal(a, b)


# -- input edge cases ------------------------------------------------------------------------


@pytest.mark.unit
def test_every_generated_mjcf_parses_whatever_the_model_name():
    import mujoco

    for name in ['a"b--c<d>&e', "x-", "tab\there", "élève", "--"]:
        doc = dict(PAPER, name=name)
        m = dualarm.model_from_json(json.dumps(doc), "n.json")
        for v in mjcf.VARIANTS:
            mujoco.MjModel.from_xml_string(mjcf.build(m, v))


@pytest.mark.unit
def test_duplicate_keys_are_refused_and_a_bom_is_accepted(tmp_path):
    dup = tmp_path / "dup.json"
    dup.write_text(json.dumps(PAPER).replace('"mass": 2.0', '"mass": 2.0, "mass": 3.0'))
    with pytest.raises(ModelError, match='duplicate key "mass"'):
        dualarm.load_model(dup)
    bom = tmp_path / "bom.json"
    bom.write_text("\ufeff" + json.dumps(PAPER), encoding="utf-8")
    assert dualarm.load_model(bom).name == "paper"


@pytest.mark.unit
def test_an_endless_file_is_refused_by_size(capsys):
    with pytest.raises(ModelError, match="not a regular file"):
        dualarm.load_model("/dev/zero")  # a device: never read
    assert main(["validate", "--scenario", "/dev/zero"]) == 2
    big = Path(tempfile.gettempdir()) / f"dualarm-big-{os.getpid()}.json"
    try:
        with open(big, "wb") as fh:  # a sparse regular file just over the cap
            fh.truncate((16 << 20) + 1)
        with pytest.raises(ModelError, match="larger than 16 MiB"):
            dualarm.load_model(big)
    finally:
        big.unlink()


@pytest.mark.unit
@pytest.mark.parametrize(
    "argv",
    [
        ["validate", "--scenario", "{f}"],
        ["simulate", "{f}", "-o", "t.csv"],
        ["check-scene", "{f}"],
        ["check-arm", "{f}", "--hand", "right_hand"],
        ["validate", "--scene", "{f}", "--scenario", "{rac3}"],
        ["validate", "--scene", "{scene}", "--scenario", "{f}"],
        ["report", "{d}"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_a_fifo_or_a_device_as_an_input_is_refused_by_name_not_read(argv, tmp_path, capsys):
    """A FIFO, a device or a folder where a file is read is refused, naming the path, before it
    is opened to read (a FIFO as the scene file blocked forever; SIGTERM could not end it)."""
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    scenes = MODELS / "scenes"
    d = tmp_path / "rep"
    d.mkdir()
    os.mkfifo(d / "report.json")
    for f in (fifo, "/dev/zero"):
        subst = {"f": str(f), "rac3": str(scenes / "two_pandas_box_point_rac.json"),
                 "scene": str(scenes / "two_pandas_box_point.json"), "d": str(d)}  # fmt: skip
        assert main([a.format(**subst) for a in argv]) == 2
        err = capsys.readouterr().err
        named = str(d / "report.json") if argv[0] == "report" else str(f)
        assert f"{named}: " in err and ("not a regular file" in err or "not a file" in err), err
        assert err.count("\n") == 1, err


ARM_MJCF = """<mujoco><compiler meshdir="meshes"/>{include}
<asset><mesh name="m" file="{mesh}"/></asset>
<worldbody><body name="b"><joint name="j" type="hinge"/><geom size="0.1" mass="1"/>
<site name="hand"/></body></worldbody></mujoco>"""


@pytest.mark.unit
@pytest.mark.parametrize("which", ["include", "mesh", "folder"])
def test_a_fifo_that_an_mjcf_names_is_refused_before_mujoco_opens_it(tmp_path, capsys, which):
    """An ``<include>`` or a mesh of an arm file that is a FIFO blocked MuJoCo's compile for
    good: refused by name, exit 2, at once (a missing mesh is still MuJoCo's message)."""
    (tmp_path / "meshes").mkdir()
    os.mkfifo(tmp_path / "inc.xml")
    os.mkfifo(tmp_path / "meshes" / "hand.stl")
    (tmp_path / "meshes" / "dir.stl").mkdir()
    include = '<include file="inc.xml"/>' if which == "include" else ""
    mesh = {"include": "none.stl", "mesh": "hand.stl", "folder": "dir.stl"}[which]
    arm = tmp_path / "arm.xml"
    arm.write_text(ARM_MJCF.format(include=include, mesh=mesh))
    assert main(["check-arm", str(arm), "--hand", "hand", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    named = {"include": "inc.xml", "mesh": "meshes/hand.stl", "folder": "meshes/dir.stl"}[which]
    assert f"{tmp_path / named}: " in err and err.count("\n") == 1, err
    assert ("is a folder" if which == "folder" else "not a regular file (a FIFO)") in err


def _validate_doc(tmp_path, doc):
    """``dualarm validate`` (pads) on a scenario document: exit code and report.json."""
    f = tmp_path / "scenario.json"
    f.write_text(json.dumps(doc))
    out = tmp_path / "r"
    rc = main(["validate", "--scenario", str(f), "--variant", "pads", "--out", str(out), "--quiet"])
    return rc, json.loads((out / "report.json").read_text())


@pytest.mark.e2e
@pytest.mark.parametrize("t_end", [0.001, 0.005, 0.3])  # 0.001: dt = t_end, one period
def test_short_scenarios_run_through_every_level(tmp_path, t_end):
    doc = dict(SCEN, t_end=t_end, name=f"short_{int(t_end * 1000)}")
    doc["trajectory"] = dict(SCEN["trajectory"], duration=t_end)
    doc["model"] = str(MODELS / "paper.json")
    rc, rep = _validate_doc(tmp_path, doc)
    assert rc in (0, 1)
    assert {c["level"] for c in rep["checks"]} == {"L1", "L2", "L3", "L4"}


# -- sweeps: workers die with their parent, interruptions keep what finished -----------------


def _children(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    st = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True)
    return bool(st.stdout.strip()) and not st.stdout.strip().startswith("Z")


@pytest.fixture
def sweeps():
    """Start ``dualarm sweep`` subprocesses; whatever a test leaves running is killed with its
    workers afterwards (a failing test leaves no orphan)."""
    started = []

    def start(tmp_path, samples):
        p, kids = _start_sweep(tmp_path, samples)
        started.append((p, kids))
        return p, kids

    yield start
    for p, kids in started:
        for pid in [p.pid, *kids, *_children(p.pid)]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        p.wait(timeout=30)


def _start_sweep(tmp_path, samples):
    """A ``dualarm sweep`` subprocess (2 workers), returned once both workers run."""
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dualarm.cli",
            "sweep",
            str(MODELS / "paper_rac.json"),
            "--samples",
            str(samples),
            "--jobs",
            "2",
            "--out",
            str(tmp_path / "s"),
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=sigint_default,
    )
    deadline = time.time() + 30
    kids = []
    while time.time() < deadline and len(kids) < 2:
        time.sleep(0.3)
        kids = _children(p.pid)
    assert len(kids) >= 2, "the pool did not start"
    return p, kids


@pytest.mark.e2e
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_sweep_workers_die_with_their_parent(tmp_path, sig, sweeps):
    p, kids = sweeps(tmp_path, 20)
    p.send_signal(sig)
    p.wait(timeout=60)
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids), "orphan workers"
    if sig == signal.SIGTERM:
        assert p.returncode == 130
        # the workers had not finished a sample (paper_rac samples take 5-20 s): nothing written
        assert not (tmp_path / "s").exists()
    leftovers = [q.name for q in tmp_path.iterdir() if q.name.startswith(".")]
    assert leftovers == [] or sig == signal.SIGKILL  # SIGKILL cannot clean up; SIGTERM must


@pytest.mark.e2e
def test_an_interruption_while_the_sweep_report_is_written_keeps_it(tmp_path, monkeypatch):
    from dualarm.tools import sweep

    real = sweep.write

    def interrupted_write(doc, out):
        os.kill(os.getpid(), signal.SIGINT)  # arrives while writing: held until written
        return real(doc, out)

    monkeypatch.setattr(sweep, "write", interrupted_write)
    rc = main(
        [
            "sweep",
            str(MODELS / "paper_rac.json"),
            "--samples",
            "1",
            "--jobs",
            "1",
            "--out",
            str(tmp_path / "s"),
            "--quiet",
        ]
    )
    assert rc == 130
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert doc["samples_done"] == 1


@pytest.mark.e2e
def test_sweep_input_errors_are_exit_2(tmp_path, capsys):
    base = str(MODELS / "paper_rac.json")
    assert main(["sweep", base, "--samples", "1000000", "--out", str(tmp_path / "a")]) == 2
    assert "samples <= 10000" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({k: v for k, v in SCEN.items() if k != "trajectory"}))
    assert main(["sweep", str(bad), "--samples", "1", "--out", str(tmp_path / "b")]) == 2
    t0 = time.time()
    rc = main(
        [
            "sweep",
            base,
            "--samples",
            "1",
            "--scheduler",
            "tcp://127.0.0.1:9",
            "--out",
            str(tmp_path / "c"),
        ]
    )
    assert rc == 2 and time.time() - t0 < 25
    assert "no Dask scheduler answered" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


# -- random documents: a named error or finite output, never a crash -------------------------


def _perturb(rng, doc):
    """A random edit of a JSON document: change, delete or retype one leaf."""
    paths = []

    def walk(node, path):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, path + [k])
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, path + [i])
        paths.append(path)

    walk(doc, [])
    path = paths[rng.integers(len(paths))]
    if not path:
        return doc
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    choice = rng.integers(6)
    leaf = path[-1]
    if choice == 0 and isinstance(parent, dict):
        del parent[leaf]
    elif choice == 1:
        parent[leaf] = float(rng.choice([0.0, -1.0, 1e300, -1e-300, 1e6]))
    elif choice == 2:
        parent[leaf] = "x"
    elif choice == 3:
        parent[leaf] = None
    elif choice == 4:
        parent[leaf] = [1.0] * int(rng.integers(0, 5))
    elif isinstance(parent[leaf], int | float) and not isinstance(parent[leaf], bool):
        parent[leaf] = parent[leaf] * float(rng.uniform(-3, 3))
    return doc


@pytest.mark.unit
def test_random_scenario_documents_give_a_named_error_or_finite_output():
    rng = np.random.default_rng(2026)
    outcomes = {"error": 0, "ran": 0}
    for _ in range(120):
        doc = json.loads(json.dumps(SCEN))
        doc["model"] = json.loads(json.dumps(PAPER))
        doc["t_end"] = 0.02
        for _ in range(int(rng.integers(1, 3))):
            doc = _perturb(rng, doc)
        try:
            s = dualarm.scenario_from_json(json.dumps(doc), "random.json", MODELS)
            tr = dualarm.simulate(s)
        except dualarm.DualArmError as e:
            assert str(e), "an error must say what it is"
            outcomes["error"] += 1
            continue
        n = len(tr["t"])
        for key in ("q", "qd", "tau", "phi", "V_I"):
            assert np.all(np.isfinite(tr[key][:n])), key
        assert tr["failure"] is None or isinstance(tr["failure"], str)
        outcomes["ran"] += 1
    assert outcomes["error"] > 10 and outcomes["ran"] > 10, outcomes


def _write_reports(out, n, tag):
    from dualarm.outputs.report import SCHEMA, ReportWriter

    for k in range(n):
        w = ReportWriter(out)
        (w.tmp / "payload.txt").write_text(f"{tag} {k}\n" * 100)
        (w.tmp / "report.json").write_text(json.dumps({"schema": SCHEMA}))
        from dualarm.outputs.staging import commit_stage

        commit_stage(w.tmp, out, "report")


@pytest.mark.e2e
def test_concurrent_writers_to_one_out_are_serialised(tmp_path):
    import multiprocessing as mp

    out = tmp_path / "r"
    ctx = mp.get_context("fork")
    # without the lock this fails (measured: 3 of 4 writers died with FileNotFoundError or
    # "Directory not empty" in 400 rounds, leaving .r.old-* and .r.tmp-* behind)
    procs = [ctx.Process(target=_write_reports, args=(out, 300, t)) for t in "abcd"]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    text = (out / "payload.txt").read_text()
    assert len(set(text.split("\n")) - {""}) == 1  # one writer's whole report, not a mix
    assert _litter(tmp_path) == []


@pytest.mark.unit
def test_runs_longer_than_the_memory_bound_are_refused_by_the_loader():
    """1e6 periods (1000 s at 1 kHz) peak at 0.73 GB in `simulate` (measured); longer runs
    are refused up front instead of exhausting memory (1e7 periods took 7 GB)."""
    doc = dict(SCEN, t_end=1000.001, model=str(MODELS / "paper.json"))
    with pytest.raises(ModelError, match="at most 1e6"):
        dualarm.scenario_from_json(json.dumps(doc), "long.json", MODELS)
    doc["t_end"] = 1000.0
    assert dualarm.scenario_from_json(json.dumps(doc), "ok.json", MODELS).steps == 1_000_000


@pytest.mark.unit
def test_step_rows_refuses_a_changed_aux_width_before_stepping():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    x, v, f = _meas(s)
    rows = np.array([f[0], f[1], 0.0, f[2], f[3], 0.0])
    ctrl = dualarm.Controller(s, record=True)
    tau = np.zeros(6)
    ctrl.step_rows(0.0, x, v, rows, tau, 1.0, aux=[np.zeros(2)])
    with pytest.raises(DimensionError, match="aux"):
        ctrl.step_rows(0.001, x, v, rows, tau, 1.0, aux=[np.zeros(3)])
    assert len(ctrl.trace()["t"]) == 1  # the refused call recorded nothing


@pytest.mark.e2e
def test_an_unstable_plant_is_a_reported_failure_with_its_true_time(tmp_path):
    """K_stiff 1e9, D_stiff 1e8: a physically unstable model is a finding (exit 1, report
    written, the MuJoCo warning named with the time it happened), not bad input."""
    doc = dict(SCEN, name="unstable")
    model = json.loads(json.dumps(PAPER))
    model["contact"].update(K_stiff=1e9, D_stiff=1e8)
    doc["model"] = model
    rc, rep = _validate_doc(tmp_path, doc)
    assert rc == 1
    done = [c for c in rep["checks"] if c["name"].endswith("run completed") and c["gate"]]
    assert any(c["severity"] == "fail" for c in done)
    text = " ".join(c["detail"] for c in done)
    assert "mjWARN" in text or "simulation failed" in text
    if "mjWARN" in text:
        assert "control period" in text and "the physics step from t =" in text


@pytest.mark.e2e
def test_ctrl_c_while_queueing_and_a_second_ctrl_c_exit_promptly_keeping_samples(tmp_path, sweeps):
    p, _ = sweeps(tmp_path, 400)
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    time.sleep(0.3)
    t0 = time.time()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    # the 400 queued samples would take ~10 min; what remains is the report itself (2-3 s,
    # measured 22 s on a machine running two suites at once)
    assert time.time() - t0 < 60, "the second Ctrl-C must not wait for the queue"
    # no sample had finished (paper_rac samples take 5-20 s): nothing written, no verdict
    assert not (tmp_path / "s").exists()
    assert [q.name for q in tmp_path.iterdir() if q.name.startswith(".")] == []


@pytest.mark.unit
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_whatever_a_command_raises_after_a_signal_is_the_interruption(sig, monkeypatch, capsys):
    """A signal handler's exception can surface as another one (an interrupted C-extension
    import fails with ImportError, an interrupted Rust call with a panic): after a signal it is
    the interruption, exit 130; the same error without a signal is an internal error, exit 2."""
    from dualarm import cli

    def interrupted_import(args):
        try:
            os.kill(os.getpid(), sig)  # the command's own handler raises here
            time.sleep(5)
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None
        raise AssertionError("the signal was not handled")

    monkeypatch.setattr(cli, "cmd_bench", interrupted_import)
    assert cli.main(["bench"]) == 130
    name = "terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted (SIGINT)"
    assert f"INTERRUPTED: {name}" in capsys.readouterr().err

    def failing_import(args):
        raise ImportError("initialization failed")

    monkeypatch.setattr(cli, "cmd_bench", failing_import)
    assert cli.main(["bench"]) == 2
    assert "internal error (ImportError" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is not cli._on_sigterm  # handlers restored


@pytest.mark.e2e
def test_an_output_folder_with_files_dualarm_did_not_write_is_refused_naming_them(tmp_path, capsys):
    """Each folder dualarm writes lists what it wrote (its manifest); a file or folder the
    user added there makes the next command refuse to replace it, before any work, naming the
    entry, for every folder kind (here the planar report and the 3-D scene check); without
    them it is replaced as before."""
    short = short_scenario(tmp_path, 0.05)
    scene = str(MODELS / "scenes" / "two_pandas_box_point.json")
    cases = [
        ("report", ["validate", "--scenario", str(short), "--variant", "pads", "--quiet"], 1),
        ("check", ["check-scene", scene, "--states", "5", "--duration", "0.05"], 0),
    ]
    for name, argv, rc in cases:
        out = tmp_path / name
        assert main([*argv, "--out", str(out)]) == rc
        (out / "notes.txt").write_text("keep me")
        (out / "mydata").mkdir()
        (out / "mydata" / "a.csv").write_text("1,2,3")
        capsys.readouterr()
        assert main([*argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "'mydata' and 2 more, which dualarm did not write there" in err, err
        assert (out / "notes.txt").read_text() == "keep me"
        assert (out / "mydata" / "a.csv").read_text() == "1,2,3"
        (out / "notes.txt").unlink()
        (out / "mydata" / "a.csv").unlink()
        (out / "mydata").rmdir()
        assert main([*argv, "--out", str(out)]) == rc  # its own files only: replaced
    assert _litter(tmp_path) == []


@pytest.mark.unit
@pytest.mark.parametrize(
    "argv",
    [
        ["sweep", "paper_rac", "--samples", "1"],
        ["sensitivity", "--classes", "K_stiff"],
        ["scene-sweep", str(MODELS / "scenes" / "two_pandas_box_point_rac.json"), "--samples", "1"],
    ],
    ids=["sweep", "sensitivity", "scene-sweep"],
)
def test_jobs_below_one_are_refused_and_above_the_cpus_clamped(argv, tmp_path, capsys, monkeypatch):
    """``--jobs`` between 1 and the CPUs available: below, exit 2 naming it, before any work;
    above, clamped and said (``--jobs 40`` started 40 workers, +0.8 GB; ``-5`` was accepted)."""
    from dualarm import workers

    out = ["--out", str(tmp_path / "o")]
    assert main([*argv, "--jobs", "-5", *out]) == 2
    assert "--jobs = -5" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    cpus = len(os.sched_getaffinity(0))
    assert workers.worker_count(cpus + 38) == cpus
    assert (
        f"--jobs {cpus + 38}: {cpus} CPUs available here, using {cpus}" in capsys.readouterr().err
    )
    assert workers.worker_count(1) == 1 and capsys.readouterr().err == ""


@pytest.mark.unit
def test_after_an_interruption_a_second_signal_cannot_kill_the_exit():
    """The console script's entry: once main decided 130, SIGINT and SIGTERM are ignored while
    the interpreter shuts down (its finalization restores the signals' original dispositions,
    and a second Ctrl-C 0.3 s after the first then killed a sweep: exit -2, not 130); any
    other exit code leaves them as they were."""
    code = (
        "import signal, dualarm.cli as c; c.main = lambda: {rc}; print(c.entry(), "
        "signal.getsignal(signal.SIGINT) is signal.SIG_IGN, "
        "signal.getsignal(signal.SIGTERM) is signal.SIG_IGN)"
    )
    for rc, want in ((130, "130 True True"), (1, "1 False False")):
        r = subprocess.run([sys.executable, "-c", code.format(rc=rc)], capture_output=True,
                           text=True, timeout=60)  # fmt: skip
        assert r.stdout.split() == want.split(), r.stderr


@pytest.mark.unit
@pytest.mark.parametrize("slow_s,finished", [(0.5, True), (30.0, False)])
def test_the_exit_waits_for_a_compile_the_signal_left_running(tmp_path, slow_s, finished):
    """A MuJoCo compile that a signal left running (its wait ended with the interruption)
    must not return into the interpreter's shutdown: a short one did, and the bindings crashed
    the process after the INTERRUPTED line (exit -11; 5 stops in 40 of a loop of compiles, once
    in CI's bench). The exit waits for a compile that ends within the grace (``done`` is
    written: the thread ran to its end); a longer one does not hold the exit past the grace
    (exit 130 at once, the compile left to the operating system)."""
    done = tmp_path / "done"
    code = (
        "import _thread, threading, time, dualarm.cli as c\n"
        "from dualarm.workers import interruptible\n"
        "def slow():\n"
        f"    time.sleep({slow_s})\n"
        f"    open({str(done)!r}, 'w').write('end')\n"
        "def main():\n"
        "    threading.Timer(0.2, _thread.interrupt_main).start()\n"
        "    try:\n"
        "        interruptible(slow)\n"
        "    except KeyboardInterrupt:\n"
        "        return 130\n"
        "c.main = main\n"
        "raise SystemExit(c.entry())\n"
    )
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    dt = time.perf_counter() - t0
    assert r.returncode == 130, r.stderr
    assert done.exists() is finished, (dt, r.stderr)
    if not finished:  # the grace, not the compile's 30 s (imports and load allowed for)
        assert dt < 15.0, dt
