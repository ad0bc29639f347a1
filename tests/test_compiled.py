"""Compiled controllers (the C ABI of include/dualarm_controller.h): the examples in C, C++
and Rust built on the fly with the machine's compilers and run through the harness as the
built-in controllers are, planar and 3-D; libraries that cannot be used refused before any
work (exit 2, one line naming the file and what was expected); planted misbehaviour (a
segfault, an abort, exit(0), an endless step, NaN torques, an error code) each one named failed
run, the report written, no process left behind."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

import dualarm
from dualarm.cli import main
from dualarm.controllers import load_controller

from .conftest import MODELS, ROOT, one_line_2, short_scenario, sigint_default

INCLUDE = dualarm.include_dir()  # the package's header (include/ links to it)
PLANTED = ROOT / "tests" / "c" / "planted.c"
ACTS = {"segv": 1, "abort": 2, "exit0": 3, "hang": 4, "nan": 5, "error": 6, "abi": 7,
        "no_step": 8, "create_fails": 9, "reset_fails": 10, "none": 11, "check": 12,
        "diag": 13, "bad_names": 14, "record_fails": 15}  # fmt: skip
CC = shutil.which("cc")
CXX = shutil.which("c++")
#: The mujoco package's folder: its headers and library, the 3-D examples' model library.
MJ = Path(mujoco.__file__).parent
MJ_LINK = [f"-I{MJ / 'include'}", f"-L{MJ}", f"-l:{next(MJ.glob('libmujoco.so*')).name}",
           f"-Wl,-rpath,{MJ}"]  # fmt: skip
SCENES = MODELS / "scenes"
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")


def _cc(src, out, *flags):
    """``src`` compiled into the shared library ``out`` (``flags`` after the source: the
    libraries it links come after what calls them)."""
    cmd = [CC, "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
           f"-I{INCLUDE}", str(src), "-o", str(out), *flags, "-lm"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    """Every planted library and the C example (plain and with its force sign flipped)."""
    if CC is None:
        pytest.skip("no C compiler (cc) on this machine")
    d = tmp_path_factory.mktemp("libs")
    out = {name: _cc(PLANTED, d / f"lib{name}.so", f"-DACT={act}") for name, act in ACTS.items()}
    pd = ROOT / "examples" / "c_controller" / "pd_controller.c"
    out["pd"] = _cc(pd, d / "libpd.so")
    out["pd_flipped"] = _cc(pd, d / "libpd_flipped.so", "-DFLIP_FORCE_SIGN")
    spd = ROOT / "examples" / "c_controller" / "spatial_pd_controller.c"
    out["spd"] = _cc(spd, d / "libspd.so", *MJ_LINK)
    out["spd_flipped"] = _cc(spd, d / "libspd_flipped.so", *MJ_LINK, "-DFLIP_FORCE_SIGN")
    # linked without MuJoCo: mj_loadXML unresolved
    out["unlinked"] = _cc(spd, d / "libunlinked.so", f"-I{MJ / 'include'}")
    out["no_entry"] = _cc(PLANTED, d / "libno_entry.so", "-Ddualarm_controller=another_name")
    elf = bytearray(out["none"].read_bytes())
    elf[18:20] = (183).to_bytes(2, "little")  # e_machine: aarch64
    (d / "libaarch64.so").write_bytes(bytes(elf))
    out["aarch64"] = d / "libaarch64.so"
    (d / "libtext.so").write_text("not a library\n")
    out["text"] = d / "libtext.so"
    out["missing"] = d / "libmissing.so"
    return out


@pytest.fixture(scope="module")
def rust_lib():
    """examples/rust_controller built (a workspace member: the core's build is reused)."""
    if shutil.which("cargo") is None:
        pytest.skip("no cargo on this machine")
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "dualarm-example-controller"],
                   cwd=ROOT, check=True, capture_output=True, text=True)  # fmt: skip
    return ROOT / "target" / "release" / "libdualarm_example_controller.so"


def _same(a, b, fields=None):
    """Every float field of two traces equal to the bit."""
    for k in fields or [k for k in a if k != "failure"]:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind == "f":
            assert np.array_equal(x, y), (k, np.max(np.abs(x - y)))


@pytest.mark.unit
@needs_cc
def test_the_headers_layout_is_the_cores(tmp_path):
    # the same numbers as dualarm_core::abi's layout test: C and Rust read one struct
    src = tmp_path / "layout.c"
    src.write_text('#include <stddef.h>\n#include <stdio.h>\n#include "dualarm_controller.h"\n'
                   "int main(void) { printf(\"%zu %zu %zu %zu %zu %zu %zu %u\\n\", "
                   "sizeof(dualarm_setup), offsetof(dualarm_setup, joints), "
                   "offsetof(dualarm_setup, dt), offsetof(dualarm_setup, scene_file), "
                   "sizeof(dualarm_controller_api), offsetof(dualarm_controller_api, step), "
                   "offsetof(dualarm_controller_api, record), "
                   "DUALARM_CONTROLLER_ABI); return 0; }\n")  # fmt: skip
    exe = tmp_path / "layout"
    subprocess.run([CC, "-std=c11", f"-I{INCLUDE}", str(src), "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert [int(x) for x in out] == [72, 16, 40, 64, 56, 24, 48, 1]


@pytest.mark.unit
@pytest.mark.parametrize(
    "name,says",
    [
        ("abi", "built for controller ABI version 99; this dualarm speaks version 1"),
        ("no_step", "its table's step is NULL (create, step and destroy are required)"),
        ("no_entry", "exports no dualarm_controller() (the entry point"),
        ("aarch64", "a library for aarch64 (ELF machine 183); this dualarm runs on 64-bit"),
        ("text", "not a shared library (no ELF header"),
        ("missing", "no such file"),
        ("create_fails", "create refused: this controller needs a rigid grasp"),
        ("bad_names", "diagnostics: name 1 = \"k\": letters, digits and '_', each once"),
        ("unlinked", "undefined symbol: mj_"),
    ],
)
def test_a_library_that_cannot_be_used_is_exit_2_naming_it(libs, tmp_path, capsys, name, says):
    scen = short_scenario(tmp_path, 0.05)
    out = tmp_path / "o"
    for extra in ([], ["--in-process"]):
        argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--controller",
                str(libs[name]), "--out", str(out), "--quiet", *extra]  # fmt: skip
        one_line_2(argv, capsys, f"--controller {libs[name]}: ", says)
        assert not out.exists()


@pytest.mark.unit
def test_bench_refuses_a_library_it_cannot_use_before_it_runs(libs, capsys):
    argv = ["bench", "--compiled", str(libs["abi"]), "--compiled-only", "--repeats", "1"]
    one_line_2(argv, capsys, f"--controller {libs['abi']}: built for controller ABI version 99")


@pytest.mark.unit
def test_in_process_is_for_a_compiled_library(tmp_path, capsys):
    scen = short_scenario(tmp_path, 0.05)
    spec = f"{ROOT / 'examples' / 'pd_controller.py'}:PDInternalForce"
    argv = [
        "simulate",
        str(scen),
        "--controller",
        spec,
        "--in-process",
        "-o",
        str(tmp_path / "t.npz"),
    ]
    one_line_2(argv, capsys, "--in-process: for a compiled controller library")


@pytest.mark.e2e  # its fixture builds a crate: a minute or more on a loaded, cold machine
@pytest.mark.parametrize("scenario", ["paper_rac", "paper_impedance", "paper_rigid_rac"])
def test_the_rust_crate_gives_the_builtin_controllers_trace_bit_for_bit(rust_lib, scenario):
    # examples/rust_controller: the core's controller behind the C ABI, fed the protocol's
    # vectors; in this process (no Python per period) and through the Python-stepped handle
    s = dualarm.load_scenario(MODELS / f"{scenario}.json")
    builtin = dualarm.simulate(s)
    lib = load_controller(rust_lib)
    assert builtin.get("failure") is None
    _same(builtin, dualarm.simulate(s, controller=lib))
    _same(builtin, dualarm.simulate(s, controller=lib(s)))


@pytest.mark.e2e
def test_the_rust_crate_through_validate_isolated_and_in_process(rust_lib, tmp_path):
    # both MuJoCo variants and the Rust plant: every trace file the built-in run writes, to the
    # bit (1 s of paper_rac: the squeeze ramp and most of the motion)
    scen = short_scenario(tmp_path, 1.0)
    runs = {}
    lib = ["--controller", str(rust_lib)]
    for name, extra in (("builtin", []), ("isolated", lib), ("in_process", [*lib, "--in-process"])):
        out = tmp_path / name
        assert (
            main(["validate", "--scenario", str(scen), "--out", str(out), "--quiet", *extra]) == 0
        )
        runs[name] = {f.name: dict(np.load(f)) for f in sorted(out.glob("*.npz"))}
    assert len(runs["builtin"]) == 3 and runs["builtin"].keys() == runs["isolated"].keys()
    for name in ("isolated", "in_process"):
        for f, tr in runs["builtin"].items():
            _same(tr, runs[name][f], [k for k in tr if not k.startswith("__") and k != "failure"])


@pytest.fixture(scope="module")
def pd_python_trace():
    import importlib.util

    path = ROOT / "examples" / "pd_controller.py"
    sp = importlib.util.spec_from_file_location("pd_controller_c_test", path)
    mod = importlib.util.module_from_spec(sp)
    sp.loader.exec_module(mod)
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    return s, dualarm.simulate(s, controller=mod.PDInternalForce)


@pytest.fixture(scope="module")
def cpp_lib(tmp_path_factory):
    """The C++ example (planar and 3-D in one library) built by its CMake file when cmake is
    here, else by the compiler."""
    if CXX is None:
        pytest.skip("no C++ compiler (c++) on this machine")
    src, d = ROOT / "examples" / "cpp_controller", tmp_path_factory.mktemp("cpp")
    if shutil.which("cmake"):
        b = d / "build"
        subprocess.run(["cmake", "-S", str(src), "-B", str(b), f"-DMUJOCO_DIR={MJ}"], check=True,
                       capture_output=True)  # fmt: skip
        subprocess.run(["cmake", "--build", str(b)], check=True, capture_output=True)
        return b / "libpd_controller_cpp.so"
    print("cmake not found: the C++ example built by the compiler alone")
    out = d / "libpd_controller_cpp.so"
    subprocess.run([CXX, "-std=c++17", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                    "-fvisibility=hidden", "-shared", "-fPIC", f"-I{INCLUDE}",
                    str(src / "pd_controller.cpp"), "-o", str(out), *MJ_LINK],
                   check=True)  # fmt: skip
    return out


@pytest.mark.e2e
@needs_cc
def test_the_c_and_cpp_examples_give_the_python_examples_trace(libs, cpp_lib, pd_python_trace):
    # the same controller written three times; the 4 s run differs by round-off only
    # (measured: |d tau| <= 2.2e-12 N m of 4.7, |d q| <= 7.3e-15 rad, both libraries)
    s, py = pd_python_trace
    assert py.get("failure") is None
    for lib in (libs["pd"], cpp_lib):
        tr = dualarm.simulate(s, controller=load_controller(lib))
        assert tr.get("failure") is None and len(tr["t"]) == len(py["t"]) == 4000
        np.testing.assert_allclose(tr["tau"], py["tau"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr["q"], py["q"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr["V_I"], py["V_I"], rtol=0, atol=1e-9)


@pytest.mark.e2e
@needs_cc
def test_the_c_example_passes_the_gate_and_fails_with_the_force_sign_flipped(libs, tmp_path):
    scen = MODELS / "paper_rac.json"
    verdicts = {}
    for name in ("pd", "pd_flipped"):
        out = tmp_path / name
        code = main(["validate", "--scenario", str(scen), "--variant", "pads", "--controller",
                     str(libs[name]), "--out", str(out), "--quiet"])  # fmt: skip
        doc = json.loads((out / "report.json").read_text())
        failed = [c["name"] for c in doc["checks"] if c["severity"] == "fail" and c["gate"]]
        verdicts[name] = (code, doc["summary"]["verdict"], failed)
    assert verdicts["pd"] == (0, "pass", []), verdicts
    assert verdicts["pd_flipped"][:2] == (1, "fail") and len(verdicts["pd_flipped"][2]) >= 3


def _panda_scenario(duration=None):
    from dualarm.spatial import scene3d, scene_control

    f = SCENES / "two_pandas_box_point_rac.json"
    text, scene_file = scene_control.load_scenario(f)
    if duration is not None:
        doc = json.loads(text)
        doc["duration"] = duration
        text = json.dumps(doc)
    return scene_control.Sides.same(scene3d.load_scene(scene_file)), text, str(f)


@pytest.mark.e2e
@needs_cc
def test_the_3d_c_and_cpp_examples_give_the_python_examples_trace(libs, cpp_lib):
    # examples/spatial_pd_controller.py in C and in C++, each arm's model from MuJoCo's C API
    # on its own file (the Python one reads the core's arms): the whole 5 s on the Rust plant
    # differs by round-off (measured: |d tau| <= 1.2e-11 N m of 36, |d q| <= 2.3e-14 rad)
    import importlib.util

    from dualarm.controllers import Library
    from dualarm.spatial import scene_control

    path = ROOT / "examples" / "spatial_pd_controller.py"
    sp = importlib.util.spec_from_file_location("spatial_pd_c_test", path)
    mod = importlib.util.module_from_spec(sp)
    sp.loader.exec_module(mod)
    sides, text, f = _panda_scenario()
    py = scene_control.rust_trace(sides, text, f, user=mod.SpatialPD)
    assert py.get("failure") is None and len(py["t"]) == 5000
    for lib in (libs["spd"], cpp_lib):
        tr = scene_control.rust_trace(sides, text, f, user=Library(lib))
        assert tr.get("failure") is None and len(tr["t"]) == 5000
        np.testing.assert_allclose(tr["tau"], py["tau"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr["q"], py["q"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr["V_I"], py["V_I"], rtol=0, atol=1e-9)


@pytest.mark.e2e
@needs_cc
def test_the_3d_examples_pass_the_gate_and_fail_with_the_force_sign_flipped(
    libs, cpp_lib, tmp_path
):
    # the C++ library (its 3-D controller) and the C one with its force sign flipped, each on
    # the Panda pair through validate, in the isolation host; the shipped scenario cut to 2 s
    # (the squeeze ramped over 0.2 s, the move from 0.2 s to 1.2 s, L4's last 0.5 s settled)
    doc = json.loads((SCENES / "two_pandas_box_point_rac.json").read_text())
    doc.update(scene=str(SCENES / "two_pandas_box_point.json"), duration=2.0)
    doc["trajectory"].update(start=0.2, end=1.2)
    doc["internal"]["ramp"] = 0.2
    scen = tmp_path / "two_pandas_box_point_rac.json"
    scen.write_text(json.dumps(doc))
    verdicts = {}
    for name, lib in (("cpp", cpp_lib), ("c_flipped", libs["spd_flipped"])):
        out = tmp_path / name
        code = main(["validate", "--scene", str(SCENES / "two_pandas_box_point.json"),
                     "--scenario", str(scen), "--controller", str(lib), "--out", str(out),
                     "--quiet"])  # fmt: skip
        doc = json.loads((out / "report.json").read_text())
        failed = [c["name"] for c in doc["checks"] if c["severity"] == "fail" and c["gate"]]
        verdicts[name] = (code, doc["summary"]["verdict"], failed)
    assert verdicts["cpp"] == (0, "pass", []), verdicts
    assert verdicts["c_flipped"][:2] == (1, "fail") and verdicts["c_flipped"][2], verdicts


@pytest.mark.e2e
@needs_cc
def test_a_host_forked_while_another_thread_compiles_a_model_starts(libs, monkeypatch):
    # MuJoCo's compiler holds process-wide mutexes (its mesh cache's); a controller's host
    # forked while another thread of the levels compiled a model inherited one locked, and the
    # C example's mj_loadXML of its arms waited for good (one 3-D validate in three, 120 s).
    # Here a thread compiles the Panda's file (meshes and all) without pause while hosts start.
    import threading

    from dualarm.isolation import Isolated
    from dualarm.spatial import scene_control
    from dualarm.workers import interruptible

    monkeypatch.setenv("DUALARM_CONTROLLER_INIT_S", "20")
    sides, text, f = _panda_scenario(duration=0.002)
    panda, stop, compiled = str(sides.rust.files[0]), threading.Event(), []

    def compile_forever():
        while not stop.is_set():
            compiled.append(interruptible(lambda: mujoco.MjModel.from_xml_path(panda)).nbody)
            time.sleep(0.001)

    t = threading.Thread(target=compile_forever, daemon=True)
    t.start()
    lib = Isolated(str(libs["spd"]))
    try:
        failures = [
            scene_control.rust_trace(sides, text, f, user=lib).get("failure") for _ in range(8)
        ]
    finally:
        stop.set()
        t.join()
    assert len(compiled) > 8 and failures == [None] * 8, (len(compiled), failures)


@pytest.mark.e2e
@pytest.mark.parametrize(
    "act,says",
    [
        ("segv", "its process ended (killed by SIGSEGV) in step at t = 0.0000 s"),
        ("abort", "its process ended (killed by SIGABRT) in step"),
        ("exit0", "its process ended (exit code 0) in step"),
        ("hang", "step at t = 0.0000 s did not return within 1 s (the limit, "
                 "DUALARM_CONTROLLER_STEP_S); its process was ended"),
        ("nan", "step returned tau[5] = NaN (torques must be finite)"),
        ("error", "step returned 3: joint 3 past its limit"),
        ("reset_fails", "reset returned 2: calibration file missing"),
        ("record_fails", "record returned 5: sensor model diverged"),
    ],
)  # fmt: skip
def test_a_misbehaving_library_is_one_named_failed_run(
    libs, tmp_path, monkeypatch, act, says, no_new_children
):
    monkeypatch.setenv("DUALARM_CONTROLLER_STEP_S", "1")
    scen = short_scenario(tmp_path, 0.05)
    out, junit = tmp_path / "o", tmp_path / "j.xml"
    argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--controller",
            str(libs[act]), "--out", str(out), "--junit", str(junit), "--quiet"]  # fmt: skip
    assert main(argv) == 1
    doc = json.loads((out / "report.json").read_text())
    assert doc["summary"]["verdict"] == "fail"
    (completed,) = [c for c in doc["checks"] if c["name"] == "L4 rust run completed"]
    assert f"{libs[act]}: {says}" in completed["detail"], completed["detail"]
    assert junit.is_file() and "<failure" in junit.read_text()


@pytest.mark.e2e
@pytest.mark.parametrize("plant", ["rust", "mujoco"])
def test_in_process_a_library_error_is_a_named_failure_too(libs, tmp_path, plant):
    scen = short_scenario(tmp_path, 0.05)
    for act, says in (("nan", "step returned tau[5] = NaN"), ("error", "step returned 3")):
        out = tmp_path / f"{act}.npz"
        argv = ["simulate", str(scen), "--plant", plant, "--controller", str(libs[act]),
                "--in-process", "-o", str(out)]  # fmt: skip
        assert main(argv) == 1
        tr = dualarm.outputs.trace.load(out)
        assert f"{libs[act]}: {says}" in tr.failure, tr.failure


@pytest.mark.e2e
def test_a_sweep_of_a_compiled_controller_in_worker_processes(libs, tmp_path, no_new_children):
    scen = short_scenario(tmp_path, 0.05)
    out = tmp_path / "s"
    argv = ["sweep", str(scen), "--samples", "2", "--jobs", "2", "--controller",
            str(libs["exit0"]), "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 1
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["gate"] == "fail" and doc["verdicts"]["fail"] == 2
    assert all("its process ended (exit code 0) in step" in r["failure"] for r in doc["results"])


@pytest.mark.e2e
def test_a_3d_scene_hands_the_library_the_headers_vectors(libs, no_new_children):
    # the checking library refuses a setup or a measurement that breaks the header (sizes,
    # the scene's text and path, a unit quaternion); it holds zero torques, so the arms sag:
    # the run is the protocol's, identical in the host and in this process
    from dualarm.controllers import Library
    from dualarm.isolation import Isolated
    from dualarm.spatial import scene_control

    sides, text, f = _panda_scenario(0.05)
    here = scene_control.rust_trace(sides, text, f, user=Library(libs["check"]))
    host = scene_control.rust_trace(sides, text, f, user=Isolated(str(libs["check"])))
    assert here.get("failure") is None and len(here["t"]) == 50, here.get("failure")
    _same(here, host)
    assert np.all(here["tau"] == 0.0)


@pytest.mark.unit
@needs_cc
def test_the_planar_setup_keeps_the_headers_promises(libs):
    # the planar setup: sizes of the point and the rigid grasp, the model inline, no scene
    for name in ("paper_rac", "paper_rigid_rac"):
        s = dualarm.load_scenario(MODELS / f"{name}.json")
        tr = dualarm.simulate(s, controller=load_controller(libs["check"]))
        assert tr.get("failure") is None, (name, tr.get("failure"))


@pytest.mark.unit
def test_a_scenarios_document_is_the_file_with_its_model_inline():
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    doc = json.loads(s.document)
    assert doc["model"] == json.loads((MODELS / "paper.json").read_text())
    rest = {k: v for k, v in json.loads((MODELS / "paper_rac.json").read_text()).items()}
    assert {k: v for k, v in doc.items() if k != "model"} == {
        k: v for k, v in rest.items() if k != "model"
    }
    # the document reads back as the same scenario
    again = dualarm.scenario_from_json(s.document, "<document>")
    assert json.loads(again.document) == doc


@pytest.mark.unit
def test_python_and_library_at_once_are_refused(libs):
    from dualarm._core import Controller

    s = dualarm.load_scenario(MODELS / "paper_rac.json")

    class Zero:
        def step(self, t, x, v, F):  # noqa: N803
            return [0.0] * 6

    with pytest.raises(ValueError, match="give one controller of your own, not two"):
        Controller(s, python=Zero(), library=load_controller(libs["none"]).core)


@pytest.mark.release
@needs_cc
@pytest.mark.skipif(not shutil.which("xvfb-run"), reason="no xvfb-run (.ci/run installs it)")
def test_view_runs_a_compiled_controller_in_a_virtual_display(libs):
    # `dualarm view` with the C example: in its host and in-process, the run completes (exit 0);
    # a library whose step fails stops the run, named (exit 1)
    view = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-m", "dualarm",
            "view", str(MODELS / "paper_rac.json"), "--speed", "8", "--no-hold"]  # fmt: skip
    for extra in ([], ["--in-process"]):
        r = subprocess.run([*view, "--controller", str(libs["pd"]), *extra], capture_output=True,
                           text=True, timeout=300)  # fmt: skip
        assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    r = subprocess.run([*view, "--controller", str(libs["error"])], capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == 1 and "step returned 3: joint 3 past its limit" in r.stdout, r.stdout


@pytest.mark.e2e
@needs_cc
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_library_that_never_returns_in_process_still_ends_on_a_signal(libs, tmp_path, sig):
    # in-process a hung step holds the main thread, where Python's handlers run: the wake-up
    # pipe's watchdog ends the command (exit 130, nothing written) a grace period after the
    # signal; signalled once the library says it is in its step, allowing for a loaded machine
    scen, mark, out = short_scenario(tmp_path, 0.05), tmp_path / "in_step", tmp_path / "t.npz"
    cmd = [sys.executable, "-m", "dualarm", "simulate", str(scen), "--controller",
           str(libs["hang"]), "--in-process", "-o", str(out)]  # fmt: skip
    env = dict(os.environ, DUALARM_TEST_MARK=str(mark))
    p = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True,
                         preexec_fn=sigint_default)  # fmt: skip
    try:
        t0 = time.monotonic()
        while not mark.exists():
            assert p.poll() is None and time.monotonic() - t0 < 120, "never reached its step"
            time.sleep(0.05)
        p.send_signal(sig)
        t1 = time.monotonic()
        _, err = p.communicate(timeout=60)
        took = time.monotonic() - t1
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    print(f"[stop] in-process hung library, signal {int(sig)}: exit {p.returncode} in {took:.2f} s")
    assert p.returncode == 130, err
    assert "INTERRUPTED" in err and "did not return within 3 s" in err, err
    assert not out.exists()


@pytest.mark.e2e
@needs_cc
def test_a_librarys_own_diagnostics_are_recorded_on_every_plant_and_path(libs, tmp_path):
    # the C example records its own squeeze estimate and PI integral: in the trace of the Rust
    # plant and of MuJoCo (native and Python loops), in-process and through the host, one row
    # per trace row; its estimate is the core's V_I (the same formula; measured 3.6e-15 N)
    from dualarm.isolation import Isolated
    from dualarm.reference.mujoco_plant import run_mujoco

    s = dualarm.load_scenario(short_scenario(tmp_path, 0.2))
    lib, host = load_controller(libs["pd"]), Isolated(str(libs["pd"]))
    runs = {
        "rust": dualarm.simulate(s, controller=lib),
        "rust, host": dualarm.simulate(s, controller=host),
        "native": run_mujoco(s, "pads", controller=lib),
        "native, host": run_mujoco(s, "pads", controller=host),
        "python loop, host": run_mujoco(s, "pads", loop="python", controller=host),
    }
    for name, tr in runs.items():
        assert tr.get("failure") is None and tr["user_names"] == ["v_i", "int_f"], name
        assert tr["user"].shape == (len(tr["t"]), 2) == (200, 2), name
        np.testing.assert_allclose(tr["user"][:, 0], tr["V_I"][:, 0], rtol=0, atol=1e-12)
    _same(runs["rust"], runs["rust, host"], ["user", "tau"])
    # the file keeps them, named; a Python controller's trace has none
    f = tmp_path / "t.npz"
    dualarm.outputs.trace.save(f, runs["native"])
    back = dualarm.outputs.trace.load(f)
    assert back["user_names"] == ["v_i", "int_f"] and np.array_equal(
        back["user"], runs["native"]["user"]
    )
    assert "user" not in dualarm.simulate(s)


@pytest.mark.e2e
@needs_cc
def test_a_3d_librarys_own_diagnostics_are_recorded(libs, no_new_children):
    from dualarm.controllers import Library
    from dualarm.isolation import Isolated
    from dualarm.spatial import scene_control

    sides, text, f = _panda_scenario(0.05)
    for user in (Library(libs["diag"]), Isolated(str(libs["diag"]))):
        for tr in (scene_control.rust_trace(sides, text, f, user=user),
                   scene_control.mujoco_trace(sides, text, f, user=user)):  # fmt: skip
            assert tr["user_names"] == ["k", "t"]
            np.testing.assert_array_equal(tr["user"][:, 0], np.arange(len(tr["t"])))
            np.testing.assert_array_equal(tr["user"][:, 1], tr["t"][:, 0])
