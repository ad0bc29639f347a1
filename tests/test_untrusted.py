"""Untrusted inputs stay inside their box: a copied report folder cannot make ``dualarm report``
write or read outside it, a controller cannot fake a verdict, every input file goes through one
reader (size cap, UTF-8, strict JSON, duplicate keys, depth) and every refusal is exit 2 with one
line naming the path and the cause, before any work."""

import json
import os
import shutil

import numpy as np
import psutil
import pytest

import dualarm
from dualarm import inputs
from dualarm.cli import main

from .conftest import MODELS, one_line_2, short_scenario

SCEN = json.loads((MODELS / "paper_rac.json").read_text())

CONTROLLERS = '''
import os, sys

class Exit0:
    def __init__(self, s): pass
    def step(self, t, x, v, F): sys.exit(0)

class OsExit:
    def __init__(self, s): pass
    def step(self, t, x, v, F): os._exit(0)

class Interrupt:
    def __init__(self, s): pass
    def step(self, t, x, v, F): raise KeyboardInterrupt

class Fork:
    def __init__(self, s): pass
    def step(self, t, x, v, F):
        if os.fork() == 0:
            sys.exit(0)
        return [0.0] * 6

class BadReset:
    def __init__(self, s): pass
    def reset(self): raise RuntimeError("boom in reset")
    def step(self, t, x, v, F): return [0.0] * 6

class BadInit:
    def __init__(self, s): raise RuntimeError("boom in init")
    def step(self, t, x, v, F): return [0.0] * 6

class Endless:
    def __init__(self, s): pass
    def step(self, t, x, v, F):
        while True:
            pass

class SlowInit:
    def __init__(self, s):
        import time
        time.sleep(1e6)
    def step(self, t, x, v, F): return [0.0] * 6

class Late:
    """Exits after 20 periods: the rows before are kept."""
    def __init__(self, s): self.k = 0
    def step(self, t, x, v, F):
        self.k += 1
        if self.k > 20:
            os._exit(0)
        return [0.0] * 6
'''


def _short(folder, t_end=0.05):
    return short_scenario(folder, t_end, name="short_rac")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A report folder that ``dualarm validate`` wrote (a short scenario, pads)."""
    d = tmp_path_factory.mktemp("rep")
    scen = _short(d)
    assert main(["validate", "--scenario", str(scen), "--variant", "pads", "--out",
                 str(d / "r"), "--quiet"]) in (0, 1)  # fmt: skip
    return d / "r"


@pytest.fixture()
def copy(report, tmp_path):
    """A copy of the report folder to tamper with, and a victim folder beside it."""
    c = tmp_path / "r"
    shutil.copytree(report, c)
    (tmp_path / "victim").mkdir()
    (tmp_path / "victim" / "short_rac_pads.png").write_bytes(b"a user's file")
    return c


def _edit(folder, fn):
    doc = json.loads((folder / "report.json").read_text())
    fn(doc)
    (folder / "report.json").write_text(json.dumps(doc))


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# -- dualarm report: names inside the folder, traces that are traces --------------------------


@pytest.mark.e2e
@pytest.mark.parametrize(
    "key,name",
    [
        ("png", "../victim/short_rac_pads.png"),
        ("png", "/tmp/dualarm_probe_abs/short_rac_pads.png"),
        ("gif", "/etc/passwd"),
        ("gif", "../victim/short_rac_pads.gif"),
        ("traces", "sub/short_rac_rust.npz"),
        ("png", ".hidden_pads.png"),
    ],
)
def test_report_names_outside_the_folder_are_refused_before_anything_is_written(
    copy, capsys, key, name
):
    _edit(copy, lambda d: d["artifacts"].__setitem__(key, [name]))
    before = _snapshot(copy)
    one_line_2(["report", str(copy)], capsys, repr(name), "report.json")
    assert _snapshot(copy) == before  # nothing rewritten, not even report.html
    assert (copy.parent / "victim" / "short_rac_pads.png").read_bytes() == b"a user's file"
    assert sorted(p.name for p in (copy.parent / "victim").iterdir()) == ["short_rac_pads.png"]
    assert not os.path.exists("/tmp/dualarm_probe_abs")


@pytest.mark.e2e
def test_a_trace_symlinked_out_of_the_folder_is_not_read(copy, capsys, tmp_path):
    outside = tmp_path / "outside.npz"
    shutil.move(copy / "short_rac_rust.npz", outside)
    (copy / "short_rac_rust.npz").symlink_to(outside)
    one_line_2(["report", str(copy)], capsys, "short_rac_rust.npz", "outside")


@pytest.mark.e2e
def test_a_symlink_inside_the_folder_is_followed(copy):
    shutil.move(copy / "short_rac_rust.npz", copy / "real.npz")
    (copy / "short_rac_rust.npz").symlink_to("real.npz")
    assert main(["report", str(copy)]) == 0


@pytest.mark.e2e
def test_the_embedded_files_are_the_reports_own(copy):
    assert main(["report", str(copy)]) == 0
    html = (copy / "report.html").read_text()
    assert "cm9vdDp4OjA6MDo" not in html  # base64 of "root:x:0:0:" (/etc/passwd)


def _npz_without(src, dst, key=None, **replace):
    z = dict(np.load(src, allow_pickle=False))
    if key:
        del z[key]
    z.update(replace)
    np.savez(dst, **z)


@pytest.mark.e2e
@pytest.mark.parametrize(
    "what,needle",
    [
        ("garbage", "not a .npz archive"),
        ("no q", "no field 'q'"),
        ("object", "not a dualarm trace"),
        ("rows", "has 3 rows"),
        ("text field", "field 'tau' is not a numeric"),
        ("bomb", "expands beyond"),
    ],
)
def test_a_bad_trace_is_named_with_its_cause(copy, capsys, what, needle, monkeypatch):
    p = copy / "short_rac_rust.npz"
    if what == "garbage":
        p.write_bytes(os.urandom(2000))
    elif what == "no q":
        _npz_without(p, p, "q")
    elif what == "object":
        _npz_without(p, p, q=np.array([object()] * 50, dtype=object))
    elif what == "rows":
        _npz_without(p, p, q=np.zeros((3, 6)))
    elif what == "text field":
        _npz_without(p, p, tau=np.array(["x"] * 50))
    else:  # the cap made small: the archive fits on disk but expands beyond it
        monkeypatch.setattr(inputs, "MAX_TRACE_BYTES", p.stat().st_size)
    one_line_2(["report", str(copy)], capsys, str(p), needle)


@pytest.mark.e2e
@pytest.mark.parametrize(
    "content,needle",
    [
        (b"[" * 100_000, "nested deeper than 64"),
        (b'{"schema": "dualarm.report/2", "schema": "x"}', "duplicate key 'schema'"),
        (b"\xff\xfe{}", "not UTF-8 text (byte 0xff at offset 0)"),
        (b"", "empty file"),
        (b'{"schema": ', "not JSON (Expecting value at line 1 column 12)"),
        (b"[1, 2]", "top level is a JSON list"),
        (b" " * ((16 << 20) + 1) + b"{}", "larger than 16 MiB"),
    ],
)
def test_a_bad_report_json_is_named_with_its_cause(copy, capsys, content, needle):
    (copy / "report.json").write_bytes(content)
    one_line_2(["report", str(copy)], capsys, str(copy / "report.json"), needle)


@pytest.mark.e2e
def test_a_duplicate_key_deep_in_a_real_report_is_refused(copy, capsys):
    text = (copy / "report.json").read_text()
    text = text.replace('"suite":', '"suite": "x", "suite":', 1)
    (copy / "report.json").write_text(text)
    one_line_2(["report", str(copy)], capsys, "duplicate key 'suite'")


# -- the input reader: every kind of file ---------------------------------------------------


@pytest.mark.unit
def test_every_input_kind_goes_through_the_reader(tmp_path, capsys):
    scen = _short(tmp_path)
    big = tmp_path / "big.xml"
    big.write_text("<mujoco>" + " " * (20 << 20) + "</mujoco>")
    bad = tmp_path / "bad.xml"
    bad.write_bytes(b'<mujoco model="\xff"/>')
    dup = tmp_path / "dup.json"
    dup.write_text('{"a": 1, "a": 2}')
    common = ["--scenario", str(scen), "--out", str(tmp_path / "o"), "--quiet"]
    one_line_2(["validate", "--mjcf", str(big), *common], capsys, str(big), "16 MiB")
    one_line_2(["validate", "--mjcf", str(bad), *common], capsys, str(bad), "not UTF-8")
    argv = ["sweep", str(scen), "--ranges", str(dup), "--samples", "1", "--out",
            str(tmp_path / "s"), "--quiet"]  # fmt: skip
    one_line_2(argv, capsys, str(dup), "duplicate key 'a'")
    assert not (tmp_path / "o").exists() and not (tmp_path / "s").exists()
    with pytest.raises(dualarm.InputError, match="duplicate key 'a'"):
        from dualarm.gate.checks import load_tolerances

        load_tolerances(dup)


# -- outputs: checked before the work, named in every error ----------------------------------


@pytest.mark.unit
def test_outputs_into_impossible_places_are_refused_before_the_work(tmp_path, capsys):
    scen = _short(tmp_path)
    out = tmp_path / "o"
    for flag, target in (("--junit", "/proc/junit.xml"), ("--summary-md", "/proc/x/summary.md")):
        argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--out", str(out),
                flag, target, "--quiet"]  # fmt: skip
        one_line_2(argv, capsys, target)
        assert not out.exists()  # refused before the work: no report was written


@pytest.mark.e2e
def test_a_full_disk_for_the_summary_names_the_path_after_printing_the_verdict(tmp_path, capsys):
    scen = _short(tmp_path)
    argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--out",
            str(tmp_path / "o"), "--summary-md", "/dev/full", "--quiet"]  # fmt: skip
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert "/dev/full: No space left on device" in cap.err
    assert "gate" in cap.out  # the verdict was printed before the failed write


# -- controllers: nothing they do makes a verdict ---------------------------------------------


@pytest.fixture()
def ctl(tmp_path):
    p = tmp_path / "se.py"
    p.write_text(CONTROLLERS)
    return p


@pytest.mark.e2e
@pytest.mark.parametrize(
    "cls,says",
    [
        ("Exit0", "step raised SystemExit: 0"),
        ("OsExit", "its process ended (exit code 0) in step"),
        ("Interrupt", "step raised KeyboardInterrupt"),
        ("Fork", "tried to fork a process in step"),
        ("BadReset", "reset raised RuntimeError: boom in reset"),
    ],
)
def test_a_controller_cannot_end_validate_with_a_pass(
    tmp_path, ctl, capsys, cls, says, no_new_children
):
    scen = _short(tmp_path)
    out, junit = tmp_path / "o", tmp_path / "j.xml"
    argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--controller",
            f"{ctl}:{cls}", "--out", str(out), "--junit", str(junit), "--quiet"]  # fmt: skip
    assert main(argv) == 1
    doc = json.loads((out / "report.json").read_text())
    assert doc["summary"]["verdict"] == "fail"
    assert f"{ctl}:{cls}: {says}" in json.dumps(doc)
    assert junit.is_file() and "<failure" in junit.read_text()


@pytest.mark.e2e
def test_a_controller_cannot_end_simulate_with_a_pass(tmp_path, ctl, capsys, no_new_children):
    scen = _short(tmp_path)
    for plant in ("rust", "mujoco"):
        out = tmp_path / f"{plant}.npz"
        argv = ["simulate", str(scen), "--plant", plant, "--controller", f"{ctl}:Late",
                "-o", str(out)]  # fmt: skip
        assert main(argv) == 1
        tr = dualarm.outputs.trace.load(out)
        assert len(tr["t"]) == 20 and "its process ended (exit code 0) in step" in tr.failure


@pytest.mark.e2e
def test_a_controller_that_raises_in_init_is_exit_2_naming_it(tmp_path, ctl, capsys):
    scen = _short(tmp_path)
    argv = ["validate", "--scenario", str(scen), "--controller", f"{ctl}:BadInit", "--out",
            str(tmp_path / "o"), "--quiet"]  # fmt: skip
    one_line_2(argv, capsys, f"{ctl}:BadInit", "__init__ raised RuntimeError: boom in init")
    assert not (tmp_path / "o").exists()


@pytest.mark.e2e
def test_a_sweep_with_an_exiting_controller_fails_and_writes_its_report(tmp_path, ctl, capsys):
    scen = _short(tmp_path)
    out = tmp_path / "s"
    argv = ["sweep", str(scen), "--samples", "2", "--jobs", "2", "--controller",
            f"{ctl}:Exit0", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 1
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["gate"] == "fail" and doc["verdicts"]["fail"] == 2
    assert all("step raised SystemExit" in r["failure"] for r in doc["results"])


@pytest.mark.unit
def test_the_isolated_controller_gives_the_in_process_trace_bit_for_bit(tmp_path, no_new_children):
    from dualarm.controllers import load
    from dualarm.isolation import Isolated

    s = dualarm.load_scenario(_short(tmp_path, t_end=0.3))
    spec = f"{MODELS.parent / 'examples' / 'pd_controller.py'}:PDInternalForce"
    a = dualarm.simulate(s, controller=load(spec))
    b = dualarm.simulate(s, controller=Isolated(spec))
    assert a.failure is None and b.failure is None and len(a["t"]) == 300
    for k, v in a.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, b[k], err_msg=k)


@pytest.mark.unit
def test_a_reset_that_raises_fails_the_run_in_process_too(tmp_path):
    class BadReset:
        def __init__(self, s):
            pass

        def reset(self):
            raise RuntimeError("boom in reset")

        def step(self, t, x, v, F):  # noqa: N803
            return [0.0] * 6

    tr = dualarm.simulate(_short(tmp_path), controller=BadReset)
    assert len(tr["t"]) == 0
    assert "reset() raised RuntimeError: boom in reset" in tr.failure


@pytest.mark.unit
def test_an_interrupted_sweep_claims_no_gate():
    from dualarm.tools import sweep

    doc = sweep.aggregate([], MODELS / "paper_rac.json", 10, 0, 2, None, True, 1.0, 0.0)
    assert doc["gate"] == "interrupted" and doc["samples_done"] == 0


@pytest.mark.unit
def test_a_bad_trace_csv_is_named_with_its_cause(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t [s],q[0] [rad]\n0.0,x\n")
    with pytest.raises(dualarm.InputError, match="not a dualarm trace CSV"):
        dualarm.outputs.trace.load(p)
    p.write_bytes(b"t [s]\n\xff\n")
    with pytest.raises(dualarm.InputError, match="not UTF-8"):
        dualarm.outputs.trace.load(p)


def _3d(name):
    return str(MODELS / "scenes" / name)


@pytest.mark.unit
@pytest.mark.parametrize(
    "argv",
    [
        ["validate", "--scene", _3d("two_pandas_box_point.json"), "--scenario",
         _3d("two_pandas_box_point_rac.json")],
        ["validate", "--scenario", "paper_rac"],
        ["check-scene", _3d("two_pandas_box_point.json")],
        ["scene-sweep", _3d("two_pandas_box_point_rac.json"), "--samples", "1"],
        ["scene-sensitivity", _3d("two_pandas_box_point.json")],
        ["sweep", "paper_rac", "--samples", "1"],
        ["sensitivity", "--classes", "K_stiff"],
    ],
    ids=lambda a: a[0] + (" 3-D" if any("scenes" in x for x in a) else ""),
)  # fmt: skip
def test_an_output_folder_that_cannot_be_made_is_refused_before_the_work(argv, capsys):
    """``--out`` where no folder can be made (``/proc``) is exit 2 naming it before any run
    (3-D commands found it after the whole run, 9.7 s for ``validate --scene``): stderr holds
    the one error line and no progress line of a run."""
    assert main([*argv, "--out", "/proc/dualarm/out"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualarm: error: /proc/dualarm/out: ") and err.count("\n") == 1, err


@pytest.mark.unit
def test_out_dot_and_an_empty_out_are_refused(tmp_path, monkeypatch, capsys):
    """``--out .`` (it left an empty ``..old-XXXX`` folder) and ``--out ""`` (it was ignored:
    the default folder was written) are exit 2 before any work; the folder stays empty."""
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "--scenario", "paper_rac", "--out", "."]) == 2
    assert "the working folder or a folder above it" in capsys.readouterr().err
    assert main(["check-scene", _3d("two_pandas_box_point.json"), "--out", ".."]) == 2
    assert main(["validate", "--scenario", "paper_rac", "--out", ""]) == 2
    assert "--out: an empty path" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.e2e
def test_an_endless_step_or_init_is_ended_at_its_time_limit_naming_it(
    tmp_path, ctl, capsys, monkeypatch, no_new_children
):
    """A controller's ``step`` that never returns ends the run at the per-step limit as one
    failed check naming the step's time (it hung validate, simulate and scene-sweep forever);
    an ``__init__`` that never returns is exit 2 at the construction limit, naming it."""
    scen = _short(tmp_path)
    monkeypatch.setenv("DUALARM_CONTROLLER_STEP_S", "0.5")
    out = tmp_path / "o"
    argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--controller",
            f"{ctl}:Endless", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 1
    doc = json.loads((out / "report.json").read_text())
    done = [c for c in doc["checks"] if c["name"].endswith("run completed")]
    text = " ".join(c["detail"] for c in done)
    assert "step at t = 0.0000 s did not return within 0.5 s" in text, text
    assert "DUALARM_CONTROLLER_STEP_S" in text
    monkeypatch.setenv("DUALARM_CONTROLLER_INIT_S", "0.5")
    argv = ["validate", "--scenario", str(scen), "--controller", f"{ctl}:SlowInit", "--out",
            str(tmp_path / "p"), "--quiet"]  # fmt: skip
    one_line_2(argv, capsys, f"{ctl}:SlowInit", "__init__ did not return within 0.5 s")
    assert not (tmp_path / "p").exists()
    monkeypatch.setenv("DUALARM_CONTROLLER_INIT_S", "-1")
    one_line_2(argv, capsys, "DUALARM_CONTROLLER_INIT_S = '-1'")


# -- the controller's box: the kernel refuses what could reach the verdict ----------------------

HOSTILE = '''
import ctypes, os, subprocess, tempfile, threading
import numpy as np

libc = ctypes.CDLL(None, use_errno=True)


class Base:
    """Acts once, at its third step (a run under way), then returns zero torques."""
    def __init__(self, s): self.k = 0
    def step(self, t, x, v, F):
        self.k += 1
        if self.k == 3:
            self.act()
        return [0.0] * 6


class Popen(Base):  # a process that would outlive the run
    def act(self): subprocess.Popen(["sleep", "300"])

class Exec(Base):
    def act(self): os.execv("/bin/true", ["true"])

class KillOther(Base):
    def act(self): os.kill(int(os.environ["DUALARM_TEST_VICTIM"]), 9)

class SignalParent(Base):  # SIGCONT: harmless to the test's runner should it get through
    def act(self): os.kill(os.getppid(), 18)

class Ptrace(Base):  # a debugger's attach
    def act(self):
        if libc.ptrace(16, int(os.environ["DUALARM_TEST_VICTIM"]), 0, 0) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e), "ptrace")
        libc.ptrace(17, int(os.environ["DUALARM_TEST_VICTIM"]), 0, 0)  # detach

class WriteOutside(Base):
    def act(self): open(os.environ["DUALARM_TEST_OUTSIDE"], "w").write("x")

class Fine(Base):
    """What a correct controller does: threads, BLAS, a temporary file, a signal to itself."""
    def act(self):
        th = threading.Thread(target=lambda: np.linalg.svd(np.random.rand(60, 60)))
        th.start()
        th.join()
        with tempfile.NamedTemporaryFile("w") as f:
            f.write("scratch")
        os.kill(os.getpid(), 0)
'''


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """Each protection's status in a throwaway host (what this kernel offers)."""
    from dualarm.isolation import IsolatedController

    ctl = tmp_path_factory.mktemp("box") / "hostile.py"
    ctl.write_text(HOSTILE)
    c = IsolatedController(f"{ctl}:Fine", None, construct=False)
    status, error = c.box, c.error
    c.close()
    assert error is None, error
    return status


@pytest.fixture()
def victim():
    """A process of the test's own that a controller tries to signal or attach to."""
    import subprocess

    p = subprocess.Popen(["sleep", "300"])
    yield p
    p.kill()
    p.wait()


@pytest.mark.e2e
@pytest.mark.parametrize(
    "cls,protection,says",
    [
        ("Popen", "seccomp", "step raised PermissionError: [Errno 1] Operation not permitted"),
        ("Exec", "seccomp", "step raised PermissionError: [Errno 1] Operation not permitted"),
        ("KillOther", "seccomp", "step raised PermissionError: [Errno 1]"),
        ("SignalParent", "seccomp", "step raised PermissionError: [Errno 1]"),
        ("Ptrace", "seccomp", "step raised PermissionError: [Errno 1] Operation not permitted"),
        ("WriteOutside", "landlock", "step raised PermissionError: [Errno 13] Permission denied"),
    ],
)
def test_the_box_refuses_what_could_reach_the_verdict(
    tmp_path, box, victim, monkeypatch, capsys, cls, protection, says
):
    if box[protection] != "enforced":
        pytest.skip(f"this kernel: {protection} {box[protection]}")
    ctl = tmp_path / "hostile.py"
    ctl.write_text(HOSTILE)
    outside = tmp_path / "outside.txt"
    monkeypatch.setenv("DUALARM_TEST_VICTIM", str(victim.pid))
    monkeypatch.setenv("DUALARM_TEST_OUTSIDE", str(outside))
    before = {p.pid for p in psutil.process_iter()}
    out = tmp_path / "run.npz"
    argv = ["simulate", str(_short(tmp_path)), "--plant", "rust", "--controller",
            f"{ctl}:{cls}", "-o", str(out)]  # fmt: skip
    assert main(argv) == 1
    tr = dualarm.outputs.trace.load(out)
    assert f"{ctl}:{cls}: {says}" in tr.failure and "at t = 0.0" in tr.failure
    assert len(tr["t"]) == 2  # the rows before the act are kept
    assert victim.poll() is None and psutil.Process(victim.pid).status() != "tracing-stop"
    assert not outside.exists()
    new = [p for p in psutil.process_iter(["cmdline"]) if p.pid not in before]
    assert [p.info["cmdline"] for p in new if "300" in (p.info["cmdline"] or [])] == []


@pytest.mark.e2e
def test_a_correct_controller_works_in_the_box_and_its_scratch_is_removed(tmp_path, box, capsys):
    from dualarm.isolation import IsolatedController

    ctl = tmp_path / "hostile.py"
    ctl.write_text(HOSTILE)
    out = tmp_path / "run.npz"
    argv = ["simulate", str(_short(tmp_path)), "--plant", "rust", "--controller",
            f"{ctl}:Fine", "-o", str(out)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    assert dualarm.outputs.trace.load(out).failure is None
    c = IsolatedController(f"{ctl}:Fine", dualarm.load_scenario(_short(tmp_path)))
    scratch = c.scratch
    assert c.error is None and scratch is not None and os.path.isdir(scratch)
    c.close()
    assert not os.path.exists(scratch)


@pytest.mark.unit
def test_this_machine_enforces_the_box(box):
    """The kernel of the project's machines has seccomp and Landlock ABI 6 or later: a box
    that silently stopped being entered (a wrong path, a refused filter) fails here."""
    assert box == {"seccomp": "enforced", "landlock": "enforced"}


@pytest.mark.unit
def test_the_verdict_process_is_not_dumpable_once_a_controller_is_loaded(tmp_path):
    import subprocess
    import sys

    ctl = tmp_path / "hostile.py"
    ctl.write_text(HOSTILE)
    code = (
        "import ctypes; from dualarm.isolation import load_optional; libc = ctypes.CDLL(None);"
        f"a = libc.prctl(3, 0, 0, 0, 0); load_optional({str(ctl) + ':Fine'!r});"
        "print(a, libc.prctl(3, 0, 0, 0, 0))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.split() == ["1", "0"], r.stderr


@pytest.mark.unit
def test_a_host_may_compile_a_mujoco_model_itself(tmp_path, monkeypatch):
    # the host is forked holding the harness's MuJoCo compile lock (no fork mid-compile); the
    # child lets go of its copy, or a controller that compiles through dualarm (reading its
    # arms) would wait on it until the init limit
    from dualarm.isolation import IsolatedController

    monkeypatch.setenv("DUALARM_CONTROLLER_INIT_S", "10")
    f = tmp_path / "compiles.py"
    f.write_text(
        "from dualarm.workers import interruptible\n"
        "class C:\n"
        "    def __init__(self, scenario):\n"
        "        self.n = interruptible(lambda: 6)\n"
        "    def step(self, t, x, v, F):\n"
        "        return [0.0] * self.n\n"
    )
    c = IsolatedController(f"{f}:C", dualarm.load_scenario(MODELS / "paper_rac.json"))
    try:
        assert c.error is None, c.error
    finally:
        c.close()


@pytest.mark.unit
def test_a_child_forked_while_a_thread_held_the_compile_state_compiles():
    # the shutdown's compile count (workers._COMPILES) is taken by each compile thread around
    # its compile; a child forked while another thread held it would have inherited it locked
    # and its first compile (a host reading its arms) waited for good: each child starts afresh
    import os
    import threading

    from dualarm import workers

    held, go = threading.Event(), threading.Event()

    def hold():
        with workers._COMPILES:
            held.set()
            go.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    held.wait(10)
    try:
        pid = os.fork()
        if pid == 0:  # the child: one compile, then out without the parent's teardown
            t2 = threading.Timer(5.0, lambda: os._exit(3))  # a hang ends as exit 3
            t2.start()
            os._exit(0 if workers.interruptible(lambda: 7) == 7 else 1)
        _, status = os.waitpid(pid, 0)
    finally:
        go.set()
        t.join()
    assert os.waitstatus_to_exitcode(status) == 0
