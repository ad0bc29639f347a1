"""Your controller in a process of its own, so that nothing it does can produce a verdict.

``dualarm validate | simulate | sweep | view --controller SPEC`` never imports ``SPEC`` in the
process that owns the verdict, the report and the exit code. Each run forks a *host*: a child
process that imports the module, constructs the class with the run's :class:`Scenario` (the
fork hands it over whole, nothing is serialised) and answers ``step`` and ``reset`` over a
pipe. The parent's :class:`IsolatedController` stands in for the object: the Rust core calls
its ``step`` as it would call yours, and gets the same floats back (float64 bytes, so a trace
is bit-identical to an in-process run: tested).

What a controller can do and what it becomes (the run fails, its trace's ``failure`` names the
controller and the act, the report is written and the gate says FAIL):

- raise anything in ``step``, ``reset`` or ``__init__``, including ``SystemExit``
  (``sys.exit(0)``) and ``KeyboardInterrupt``: ``<spec>: step raised SystemExit: 0``;
- end its process (``os._exit(0)``, a crash, a signal): ``<spec>: its process ended (exit
  code 0) in step``;
- fork (``os.fork``, multiprocessing's fork): refused by the box (or, where the kernel has no
  seccomp, the forked copy ends at once), and the call fails with ``<spec>: tried to fork a
  process in step``;
- start a program, signal or attach to another process, write outside its scratch folder:
  refused by the kernel (the box, :func:`_enter_box`): ``step raised PermissionError``;
- print: its ``stdout`` goes to ``stderr``, so a command's own output stays clean.

A real Ctrl-C or SIGTERM is the parent's: hosts ignore SIGINT, die with their parent
(``PR_SET_PDEATHSIG``), and are killed when runs are cancelled (:func:`kill_all`), so an
interrupted command leaves no process behind.

The box (``bindings/src/controller_box.rs``: seccomp and Landlock, entered before the user's
module is imported) is what makes the boundary hold against a controller that sets out to
cross it; what it does not cover (reading files, the network) is in the README. Where the
kernel lacks a protection, :func:`preflight` says which.

The library API (``dualarm.simulate(s, controller=obj)``, ``dualarm.Controller(s,
python=obj)``) runs your object in your process, as you asked: there the process is yours.
"""

from __future__ import annotations

import faulthandler
import json
import math
import os
import select
import shutil
import signal
import struct
import sys
import tempfile
import threading
import weakref
from typing import Any

import numpy as np

from dualarm.errors import ValidationError
from dualarm.parallel import on_cancel

#: Exit code of a copy forked by a controller inside its host (it ends at once).
FORKED_EXIT = 70
_HEAD = struct.Struct("<cI")  # tag, payload length in bytes
_STEP = struct.Struct("<dIII")  # t, len(x), len(v), len(F)
_LIVE: weakref.WeakSet[IsolatedController] = weakref.WeakSet()
_LIVE_LOCK = threading.Lock()


class _Gone(Exception):
    """The host's end of the pipe closed."""


def _write(fd: int, tag: bytes, payload: bytes = b"") -> None:
    data = _HEAD.pack(tag, len(payload)) + payload
    while data:
        data = data[os.write(fd, data) :]


def _read_exact(fd: int, n: int) -> bytes:
    parts, got = [], 0
    while got < n:
        b = os.read(fd, n - got)
        if not b:
            raise _Gone()
        parts.append(b)
        got += len(b)
    return b"".join(parts)


#: How long your controller may take, s: to import and construct (``__init__``), and per
#: ``step`` or ``reset``. Far above what a correct controller needs (the example PD steps in
#: microseconds; importing a large library takes seconds); an endless loop is ended at the
#: limit as one failed check naming what and when. The environment variables change them.
LIMITS_S = {
    "__init__": ("DUALARM_CONTROLLER_INIT_S", 120.0),
    "call": ("DUALARM_CONTROLLER_STEP_S", 10.0),
}


def limit_s(what: str) -> tuple[str, float]:
    """The time limit for ``what`` (``__init__`` or a call): its variable and its seconds (a
    variable that is not a positive number is bad input, named)."""
    var, default = LIMITS_S["__init__" if what == "__init__" else "call"]
    text = os.environ.get(var)
    if text is None:
        return var, default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValidationError(f"{var} = {text!r}: expected a number of seconds > 0")
    return var, value


def _answered(fd: int, seconds: float) -> bool:
    """Whether ``fd`` has something to read within ``seconds`` (a signal still interrupts)."""
    ready, _, _ = select.select([fd], [], [], seconds)
    return bool(ready)


def _read(fd: int) -> tuple[bytes, bytes]:
    tag, n = _HEAD.unpack(_read_exact(fd, _HEAD.size))
    return tag, _read_exact(fd, n)


def _describe(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _failure(spec: str, what: str, e: BaseException) -> str:
    """The message of ``e`` met in ``what``: a compiled library's own (it names the library
    and its call) as it is, else ``<spec>: <what> raised <type>: <message>``."""
    text = " ".join(str(e).split())
    if isinstance(e, ValueError | RuntimeError) and text.startswith(f"{spec}: "):
        return text
    return f"{spec}: {what} raised {_describe(e)}"


def _enter_box(scratch: str) -> dict[str, str]:
    """Enter the kernel's box (``dualarm._core.enter_controller_box``: seccomp and Landlock)
    before the user's module is imported; ``scratch`` becomes the one folder it may write in
    (``TMPDIR``, :mod:`tempfile`). Returns each protection's status."""
    from dualarm import _core

    os.environ["TMPDIR"] = scratch
    tempfile.tempdir = scratch
    sys.dont_write_bytecode = True  # a cache beside the user's module is a write outside
    return dict(_core.enter_controller_box(scratch))


def _host(spec: str, scenario: Any, rd: int, wr: int, construct: bool, scratch: str) -> None:
    """The child's whole life: load, construct, then answer requests until told to quit or the
    pipe closes. Never returns (``os._exit``): the parent's stack, ``finally`` blocks and
    ``atexit`` handlers are not the child's to run."""
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        # a crash of the controller (a compiled library's segfault) is the parent's to report,
        # as one named failure: no traceback of the host's Python on the user's stderr
        faulthandler.disable()
        from dualarm import _core

        _core.die_with_parent(signal.SIGKILL)  # no orphan host (off Linux: the pipe's EOF)
        os.dup2(2, 1)
        sys.stdout = sys.stderr
        forked = []
        os.register_at_fork(
            after_in_child=lambda: os._exit(FORKED_EXIT), after_in_parent=lambda: forked.append(1)
        )
        from dualarm.controllers import instance, load

        box = _enter_box(scratch)
        what = "import"
        try:
            cls = load(spec)
            what = "__init__"
            obj = instance(cls, scenario) if construct else None
        except ValidationError as e:
            _write(wr, b"E", " ".join(str(e).split()).encode())
            return
        except BaseException as e:  # noqa: BLE001 -- whatever it is, the parent is told
            _write(wr, b"E", _failure(spec, what, e).encode())
            return
        if forked:
            _write(wr, b"E", f"{spec}: tried to fork a process in {what}".encode())
            return
        # a compiled controller's own diagnostics travel back with its torques (their names now)
        names = list(obj.diagnostic_names) if isinstance(obj, _core.CompiledController) else []
        _write(wr, b"K", json.dumps({"box": box, "diagnostics": names}).encode())
        while True:
            try:
                tag, payload = _read(rd)
            except _Gone:
                return
            if tag == b"Q":
                return
            try:
                if tag == b"S":
                    t, nx, nv, nf = _STEP.unpack_from(payload)
                    a = np.frombuffer(payload, np.float64, offset=_STEP.size)
                    x, v, f = a[:nx].copy(), a[nx : nx + nv].copy(), a[nx + nv :].copy()
                    what = "step"
                    assert obj is not None  # a step comes after the construction
                    r = obj.step(t, x, v, f)
                    r = r.tolist() if hasattr(r, "tolist") else r
                    out = np.array([_real(c) for c in r], dtype=np.float64)
                    if names:
                        out = np.concatenate([out, obj.last_diagnostics()])
                    reply = (b"T", out.tobytes())
                else:  # b"R"
                    what = "reset"
                    reset = getattr(obj, "reset", None)
                    if reset is not None:
                        reset()
                    reply = (b"K", b"")
            except BaseException as e:  # noqa: BLE001 -- SystemExit, KeyboardInterrupt too
                reply = (b"E", _failure(spec, what, e).encode())
            if forked:
                reply = (b"E", f"{spec}: tried to fork a process in {what}".encode())
                forked.clear()
            _write(wr, *reply)
    except BaseException:  # noqa: BLE001 -- a broken pipe, a signal: the host just ends
        code = 1
    finally:
        os._exit(code)


def _real(c: object) -> float:
    if isinstance(c, bool) or not isinstance(c, int | float | np.integer | np.floating):
        raise TypeError(f"tau holds {type(c).__name__} {c!r}, expected real numbers")
    return float(c)


class ControllerFailed(RuntimeError):
    """Your controller did something other than return torques (the message names it)."""


class IsolatedController:
    """Stands in for ``SPEC``'s object, which lives in a forked host (module doc): ``step``
    and ``reset`` as yours; a failure there raises :class:`ControllerFailed` naming ``spec``
    and the act."""

    def __init__(self, spec: str, scenario: Any, construct: bool = True) -> None:
        self.spec = spec
        self.pid = 0
        self.error: str | None = None
        #: Each protection of the host's box and its status (``enforced``, ``partial: ...``,
        #: ``missing: ...``), as the host reported it once constructed.
        self.box: dict[str, str] = {}
        #: A compiled controller's own diagnostics: their names, and a row per step.
        self.diagnostic_names: list[str] = []
        self._rows: list[np.ndarray] = []
        # the host's own folder, the one place it may write (the box); removed with the host
        self.scratch: str | None = tempfile.mkdtemp(prefix="dualarm-controller-")
        from dualarm.workers import MUJOCO_COMPILING, deferred_signals

        # SIGINT and SIGTERM held over the fork: a handler that raised inside the fork's
        # at-fork hooks was swallowed there ("Exception ignored") and left the logging module's
        # lock held, so the next fork from a worker thread hung forever; held, the signal is
        # raised here once the host is registered (and so is ended on the way out); and never
        # while another thread compiles a MuJoCo model (its locks would be the child's, held;
        # the child gets a lock of its own, dualarm.workers._fresh_compile_state)
        with deferred_signals(), MUJOCO_COMPILING:
            p_rd, c_wr = os.pipe()
            c_rd, p_wr = os.pipe()
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                os.close(p_rd)
                os.close(p_wr)
                _host(spec, scenario, c_rd, c_wr, construct, self.scratch)
            os.close(c_rd)
            os.close(c_wr)
            self.pid, self._rd, self._wr = pid, p_rd, p_wr
            with _LIVE_LOCK:
                _LIVE.add(self)
        try:
            tag, payload = self._call(None, "__init__")
        except ControllerFailed:  # it did not answer in time, or its process ended
            self.close()
            return
        if tag == b"E":
            self.error = payload.decode()
            self.close()
        else:
            doc = json.loads(payload)
            self.box = doc["box"]
            self.diagnostic_names = list(doc["diagnostics"])

    def _call(self, msg: tuple[bytes, bytes] | None, what: str) -> tuple[bytes, bytes]:
        var, limit = limit_s(what)
        try:
            if msg is not None:
                _write(self._wr, *msg)
            if not _answered(self._rd, limit):
                self.kill()
                status = self._reap()
                self.error = (
                    f"{self.spec}: {what} did not return within {limit:g} s (the limit, "
                    f"{var}); its process was ended ({status})"
                )
                raise ControllerFailed(self.error)
            return _read(self._rd)
        except (_Gone, BrokenPipeError):
            status = self._reap()
            self.error = f"{self.spec}: its process ended ({status}) in {what}"
            raise ControllerFailed(self.error) from None

    def _reap(self) -> str:
        try:
            _, st = os.waitpid(self.pid, 0)
        except ChildProcessError:
            return "already reaped"
        finally:
            self._close_fds()
        if os.WIFSIGNALED(st):
            return f"killed by {signal.Signals(os.WTERMSIG(st)).name}"
        return f"exit code {os.WEXITSTATUS(st)}"

    def _fail(self) -> None:
        if self.error is not None:
            raise ControllerFailed(self.error)

    def step(self, t: float, x: np.ndarray, v: np.ndarray, F: np.ndarray) -> np.ndarray:  # noqa: N803 -- the protocol's name
        """``tau`` from your controller's ``step(t, x, v, F)`` (a list of floats)."""
        self._fail()
        x, v, F = (np.ascontiguousarray(a, dtype=np.float64) for a in (x, v, F))
        payload = _STEP.pack(float(t), len(x), len(v), len(F)) + x.tobytes() + v.tobytes()
        tag, body = self._call((b"S", payload + F.tobytes()), f"step at t = {float(t):.4f} s")
        if tag == b"E":
            self.error = body.decode()
            raise ControllerFailed(self.error)
        values = np.frombuffer(body, np.float64)
        k = len(self.diagnostic_names)
        if k:
            self._rows.append(values[-k:].copy())
            values = values[:-k]
        result: np.ndarray = values.tolist()
        return result

    def reset(self) -> None:
        """Your controller's ``reset()``, if it has one."""
        self._fail()
        tag, body = self._call((b"R", b""), "reset")
        self._rows = []
        if tag == b"E":
            self.error = body.decode()
            raise ControllerFailed(self.error)

    def user_diagnostics(self, rows: int) -> tuple[list[str], np.ndarray] | None:
        """A compiled controller's own diagnostics of the run: ``(names, values)`` of its
        first ``rows`` steps, or None when it records none (a Python controller)."""
        k = len(getattr(self, "diagnostic_names", []))
        if not k:
            return None
        table = np.array(self._rows[:rows], dtype=np.float64).reshape(-1, k)
        return list(self.diagnostic_names), table

    def _close_fds(self) -> None:
        for name in ("_rd", "_wr"):
            fd = getattr(self, name, None)
            if fd is not None:
                setattr(self, name, None)
                try:
                    os.close(fd)
                except OSError:
                    pass

    def close(self) -> None:
        """End the host (asked to quit, then killed if it does not), reap it and remove its
        scratch folder."""
        scratch, self.scratch = getattr(self, "scratch", None), None
        if self.pid:
            pid, self.pid = self.pid, 0
            if getattr(self, "_wr", None) is not None:
                try:
                    _write(self._wr, b"Q")
                except OSError:
                    pass
            self._close_fds()
            try:
                os.kill(pid, signal.SIGKILL)  # a host busy in step would not read "Q"
            except ProcessLookupError:
                pass
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:
                pass
            with _LIVE_LOCK:
                _LIVE.discard(self)
        if scratch:  # the host has ended: nothing writes there any more
            shutil.rmtree(scratch, ignore_errors=True)

    def kill(self) -> None:
        """SIGKILL the host (the parent's cancel path); the run waiting on it then fails."""
        if self.pid:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 -- interpreter shutdown
            pass


def kill_all() -> None:
    """SIGKILL every live host (runs are being cancelled: their pipes close, their runs end)."""
    with _LIVE_LOCK:
        live = list(_LIVE)
    for c in live:
        c.kill()


on_cancel(kill_all)


class Isolated:
    """``--controller SPEC`` for the harness: called with a scenario, it starts an
    :class:`IsolatedController` for that run (the harness's ``instance`` calls it)."""

    def __init__(self, spec: str) -> None:
        self.spec = spec

    def __call__(self, scenario: Any) -> IsolatedController:
        return IsolatedController(self.spec, scenario)

    def __repr__(self) -> str:
        return f"Isolated({self.spec!r})"


def factory(spec: str | None, in_process: bool = False) -> Any:
    """A worker's controller factory for ``--controller spec`` (already checked by
    :func:`load_optional`): None, an :class:`Isolated` one, or (``in_process``) the compiled
    library loaded in this process."""
    if not spec:
        return None
    if in_process:
        from dualarm.controllers import Library

        return Library(spec)
    return Isolated(spec)


def load_optional(
    spec: str | None, scenario: Any = None, in_process: bool = False
) -> Isolated | Any | None:
    """The command line's ``--controller spec``: None (the scenario's own controller) when
    none is given, else an :class:`Isolated` factory that runs the controller in a process of
    its own for every run, after a check in such a process that it imports, has ``step`` and
    (given ``scenario``, a :class:`dualarm.Scenario` or a 3-D ``SpatialSetup``) constructs (a
    :class:`ValidationError` naming the spec otherwise). The calling process never imports
    ``spec``: nothing the controller does can end it or produce its verdict; it is made
    non-dumpable (``PR_SET_DUMPABLE``) for the rest of the command.

    ``in_process`` (``--in-process``, a compiled library only): the library is loaded here and
    runs on the core's loops without a host (:class:`dualarm.controllers.Library`; checked by
    creating one controller for ``scenario``): for a library you trust, a crash of it is this
    command's."""
    if not spec:
        return None
    from dualarm import _core
    from dualarm.controllers import Library, is_library

    if in_process:
        if not is_library(spec):
            raise ValidationError(
                f"--in-process: for a compiled controller library (path/libname.so), not {spec}"
            )
        lib = Library(spec)
        if scenario is not None:
            try:
                lib(scenario)
            except ValueError as e:
                raise ValidationError(f"--controller {e}") from None
        return lib

    # the verdict process is not dumpable: no debugger attach to it, no /proc/PID/mem
    _core.set_undumpable()
    return preflight(spec, scenario)


def preflight(spec: str, scenario: Any = None) -> Isolated:
    """Check, in a host, that ``spec`` imports, has ``step`` and (given ``scenario``)
    constructs; a :class:`ValidationError` naming it otherwise (exit 2, before any work)."""
    from dualarm.controllers import EXPECTED, is_library

    if ":" not in spec and not is_library(spec):
        raise ValidationError(f"--controller {spec}: {EXPECTED}")
    c = IsolatedController(spec, scenario, construct=scenario is not None)
    err, box = c.error, c.box
    c.close()
    if err is not None:
        raise ValidationError(err if err.startswith("--controller") else f"--controller {err}")
    for name, status in box.items():
        if status != "enforced":
            print(f"dualarm: warning: the controller's box: {name} {status}", file=sys.stderr)
    return Isolated(spec)
