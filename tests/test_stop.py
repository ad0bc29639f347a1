"""Stop means stop: SIGTERM and SIGINT end ``validate``, ``sweep``, ``sensitivity`` and
``bench`` in every parallel mode with exit 130 within 5 s, whatever the samples' length, with no
process left and the work that finished written; an interrupted run never says PASS or FAIL."""

import json
import signal
import subprocess
import sys
import time

import psutil
import pytest

import dualarm

from .conftest import MODELS, say_stop, short_scenario, sigint_default, signal_after_progress

pytestmark = pytest.mark.e2e

#: The promise: signal to exit within 5 s (measured here, 2 shared cores: 0.1-3.0 s; the
#: closing note of each change measures it under a CPU hog, 10 stops each, median and maximum).
PROMISE_S = 5.0
#: What a test asserts: three times the promise, so that a loaded machine (CI's, shared) does
#: not fail a command that keeps it; each test prints the time it measured.
LIMIT_S = 3 * PROMISE_S


def _start(argv, tmp_path):
    return subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        preexec_fn=sigint_default,
    )


def _none_left(kids):
    time.sleep(0.2)
    alive = []
    for k in kids:
        try:
            if k.is_running() and k.status() != psutil.STATUS_ZOMBIE:
                alive.append(k)
        except psutil.NoSuchProcess:
            pass
    assert alive == [], alive


#: An earlier sweep report in the output folder (its contents are never read, only kept).
EARLIER = '{"schema": "dualarm.sweep/2", "earlier": true}'
SWEEP_MODES = [["--jobs", "1"], ["--jobs", "2"], ["--threads", "2"]]


@pytest.mark.parametrize("mode", SWEEP_MODES, ids=lambda m: " ".join(m))
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_a_sweep_of_long_samples_stops_within_seconds(tmp_path, mode, sig):
    # paper_rac samples take 10-20 s each here: a sweep that waited for them would take that
    argv = ["sweep", str(MODELS / "paper_rac.json"), "--samples", "50", *mode, "--out", "s"]
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "sweep.json").write_text(EARLIER)  # an earlier sweep's report
    # the signal as soon as the progress bar shows the samples handed out
    dt, rc, out, err, kids = _start_stop_after_progress(argv, tmp_path, sig, r"\b0/50\b")
    assert rc == 130, err
    assert dt < LIMIT_S, dt
    _none_left(kids)
    # no sample finished: the earlier report is left as it was, never an emptier one
    assert (tmp_path / "s" / "sweep.json").read_text() == EARLIER
    # the sweep's own line, or the command's (a signal before the samples were handed out)
    assert "INTERRUPTED" in out + err and "PASS" not in out and "FAIL" not in out, (out, err)


def _short(tmp_path):
    """The paper RAC scenario cut to 0.3 s (a sweep sample or sensitivity case of ~1 s), by
    its name in ``tmp_path`` (the commands' working folder)."""
    return short_scenario(tmp_path, 0.3).name


def _start_stop_after_progress(argv, tmp_path, sig, pattern, wait_s=600.0):
    """Start the command and signal it as :func:`signal_after_progress` does."""
    return signal_after_progress(_start(argv, tmp_path), sig, pattern, wait_s)


def test_a_sweep_keeps_the_samples_that_finished_before_the_signal(tmp_path):
    argv = ["sweep", _short(tmp_path), "--samples", "400", "--jobs", "2", "--out", "s"]
    dt, rc, out, err, kids = _start_stop_after_progress(
        argv, tmp_path, signal.SIGTERM, r"\b[1-9]\d*/400\b"
    )
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert 1 <= doc["samples_done"] < 400
    assert len(doc["results"]) == doc["samples_done"]
    assert f"{doc['samples_done']}/400 samples" in out


@pytest.mark.parametrize(
    "threads,sig", [("1", signal.SIGTERM), ("2", signal.SIGTERM), ("2", signal.SIGINT)]
)
def test_validate_stops_within_seconds_and_writes_nothing_half_done(tmp_path, threads, sig):
    import os

    env = dict(os.environ, DUALARM_THREADS=threads)
    p = subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", "validate", "--out", "r"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        env=env,
    )
    dt, rc, out, err, kids = signal_after_progress(p, sig, r"\[run\] ")
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    assert "INTERRUPTED" in err.strip().splitlines()[-1]
    assert sorted(x.name for x in tmp_path.iterdir()) == []  # no report, no temporary


def test_a_controllers_validate_stops_and_leaves_no_host(tmp_path):
    pd = MODELS.parent / "examples" / "pd_controller.py"
    argv = ["validate", "--scenario", str(MODELS / "paper_rac.json"), "--controller",
            f"{pd}:PDInternalForce", "--out", "r"]  # fmt: skip
    dt, rc, out, err, kids = _start_stop_after_progress(argv, tmp_path, signal.SIGINT, r"\[run\] ")
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)


@pytest.mark.parametrize("jobs,sig", [("2", signal.SIGTERM), ("1", signal.SIGINT)])
def test_sensitivity_stops_within_seconds_and_keeps_the_finished_cases(tmp_path, jobs, sig):
    argv = ["sensitivity", "--scenario", _short(tmp_path), "--classes", "link mass,K_stiff",
            "--jobs", jobs, "--out", "n"]  # fmt: skip
    dt, rc, out, err, kids = _start_stop_after_progress(
        argv, tmp_path, sig, r"\[sensitivity\] [1-9]\d*/"
    )
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    doc = json.loads((tmp_path / "n" / "sensitivity.json").read_text())
    assert doc["interrupted"] is True and 0 < len(doc["cases"]) < doc["cases_requested"]
    assert out.strip().splitlines()[-1].startswith("INTERRUPTED")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_bench_stops_within_seconds(tmp_path, sig):
    argv = ["bench", "--repeats", "3", "--json", "b.json"]
    dt, rc, out, err, kids = _start_stop_after_progress(argv, tmp_path, sig, r"\[bench\] repeat 1/")
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    assert not (tmp_path / "b.json").exists()


def test_a_sweep_on_a_dask_cluster_stops_and_cancels_its_tasks(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        argv = ["sweep", str(MODELS / "paper_rac.json"), "--samples", "20", "--scheduler",
                cluster.scheduler_address, "--out", "s"]  # fmt: skip
        dt, rc, out, err, kids = _start_stop_after_progress(
            argv, tmp_path, signal.SIGTERM, r"\b0/20\b"
        )
        assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
        _none_left(kids)
        assert "dashboard" not in err.lower()  # this scheduler has none: no link to nothing
        with distributed.Client(cluster.scheduler_address) as c:
            deadline = time.time() + 10
            while time.time() < deadline and any(c.processing().values()):
                time.sleep(0.2)
            assert not any(c.processing().values())  # the cluster stopped the samples too
    assert not (tmp_path / "s").exists()  # no sample finished: nothing written
    # no sample had finished: nothing written (said by the sweep, or by the command when the
    # signal came before the samples were handed out)
    assert "0/20 samples finished; nothing written" in out or "INTERRUPTED" in err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_a_signal_ends_the_compile_of_a_large_model(tmp_path, sig):
    """MuJoCo compiling a user's large file (100,000 bodies, 6 MB, under the 16 MiB cap; about
    25 s here) is ended by SIGTERM or SIGINT within the promise: the compile runs beside the
    main thread, which handles the signal (it held it until the compile was done). The signal
    comes once the command has used 3 s of CPU (its imports take under 1.5 s): it is
    compiling."""
    bodies = "".join(f'<body pos="{i * 1e-3} 0 0"><geom size=".01"/></body>' for i in range(100000))
    (tmp_path / "big.xml").write_text(f"<mujoco><worldbody>{bodies}</worldbody></mujoco>")
    p = _start(["check-arm", "big.xml", "--hand", "hand"], tmp_path)
    proc = psutil.Process(p.pid)
    deadline = time.time() + 600
    while p.poll() is None and sum(proc.cpu_times()[:2]) < 3.0 and time.time() < deadline:
        time.sleep(0.05)
    assert p.poll() is None, p.stderr.read().decode()  # still compiling
    t0 = time.perf_counter()
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    dt = time.perf_counter() - t0
    say_stop(p, sig, dt)
    assert p.returncode == 130 and dt < LIMIT_S, (p.returncode, dt, err.decode())


def test_arm_sensitivity_keeps_its_finished_changes_when_stopped(tmp_path):
    """SIGTERM once the progress shows a finished planted change: exit 130 within the promise,
    and the changes finished so far written, marked interrupted, with no verdict (none were
    kept before)."""
    import importlib.util

    robosuite = importlib.util.find_spec("robosuite").submodule_search_locations[0]
    panda = f"{robosuite}/models/assets/robots/panda/robot.xml"
    argv = ["arm-sensitivity", "--arm", panda, "--hand", "right_hand", "--out", "a"]
    dt, rc, out, err, kids = _start_stop_after_progress(
        argv, tmp_path, signal.SIGTERM, r"\[arm-sensitivity\] "
    )
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    doc = json.loads((tmp_path / "a" / "arm_sensitivity.json").read_text())
    assert doc["interrupted"] is True and doc["rows"]
    assert "INTERRUPTED" in out and "no verdict" in out
    assert "**Interrupted**" in (tmp_path / "a" / "arm_sensitivity.md").read_text()


def test_an_interrupt_the_interrupted_code_swallowed_still_stops_the_native_runs(tmp_path):
    """The CLI's handlers raise the native runs' cancel flag as well as their exception: a
    KeyboardInterrupt raised while numpy.random's compiled module was being imported vanished
    there and the sweep ran on (1 stop in 5 to 12 under a CPU hog); with the flag, the next
    native run, in any thread, ends at its first poll."""
    from dualarm import _core, cli
    from dualarm.reference.mujoco_plant import run_mujoco

    s = dualarm.load_scenario(short_scenario(tmp_path, 0.3))
    try:
        try:
            cli._on_sigint(signal.SIGINT, None)
        except KeyboardInterrupt:
            pass  # what the interrupted import did with it
        with pytest.raises(KeyboardInterrupt):
            run_mujoco(s, "pads")
    finally:
        _core.cancel(False)
        cli._RECEIVED.clear()
    assert len(run_mujoco(s, "pads")["t"]) == 300  # lowered: runs go on again
