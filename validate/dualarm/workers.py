"""Worker processes (or threads) for sweeps and sensitivity runs: bounded submission, workers
that die with their parent, and Ctrl-C that keeps what finished.

``run_bounded`` keeps at most ``4 x jobs`` tasks in flight (memory stays bounded whatever the
number of tasks), hands each result to ``on_result`` as it completes, and on Ctrl-C (or a
SIGTERM the CLI turns into one) cancels what has not started and re-raises; the workers
ignore SIGINT (the parent decides) and, on Linux, get SIGTERM when the parent dies
(``PR_SET_PDEATHSIG``), so none is left behind.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable
from typing import Any, Self, TypeVar

#: Held by every MuJoCo compile of this process (:func:`interruptible`) and by the fork of a
#: controller's host (:class:`dualarm.isolation.IsolatedController`). MuJoCo's compiler keeps
#: process-wide mutexes (its asset cache's, taken for every mesh); a host forked while another
#: thread of the levels compiled a model inherited that mutex locked, and its first
#: ``mj_loadXML`` (a compiled 3-D controller reading its arms) waited forever: measured, one
#: 3-D validate in three hung its contact run for the 120 s of ``__init__``'s limit.
MUJOCO_COMPILING = threading.Lock()


def init_worker() -> None:
    """Worker initializer: ignore SIGINT; die (SIGTERM) with the parent process (Linux); the
    worker's own MuJoCo runs stay in its one thread (the processes are the parallelism)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.environ["DUALARM_THREADS"] = "1"
    from dualarm import _core

    _core.die_with_parent(signal.SIGTERM)


_T = TypeVar("_T")

#: The compiles of :func:`interruptible` inside MuJoCo now (``running``), and whether the
#: process is shutting down (``closing``: no compile starts any more). A compile thread that a
#: signal left running (the command ended its wait) must not return into an interpreter that
#: is shutting down: the thread, stopped there by Python, unwound through the MuJoCo bindings'
#: GIL release and crashed the process (SIGSEGV after the INTERRUPTED line, exit -11 instead of
#: 130; 5 stops in 40 of a loop of short compiles, once in CI's ``bench``).
_COMPILES = threading.Condition()
_COMPILE_STATE = {"running": 0, "closing": False}


def wait_for_compiles(timeout: float | None = None) -> bool:
    """The process is shutting down: no compile of :func:`interruptible` starts from now on,
    and this waits up to ``timeout`` s (``None``: as long as they take) for those inside
    MuJoCo; True when none is left. Registered with :mod:`atexit` unbounded, so that a program
    using the library never shuts down under one; the CLI bounds it first
    (:func:`dualarm.cli.entry`)."""
    with _COMPILES:
        _COMPILE_STATE["closing"] = True
        return _COMPILES.wait_for(lambda: _COMPILE_STATE["running"] == 0, timeout)


def _fresh_compile_state() -> None:
    """A forked child's own compile state: none of its compiles is running, and the locks
    are its own (the parent held :data:`MUJOCO_COMPILING` over the fork of a controller's host,
    and a thread of the parent may have held the condition's lock at the fork)."""
    global _COMPILES, MUJOCO_COMPILING
    _COMPILES = threading.Condition()
    MUJOCO_COMPILING = threading.Lock()
    _COMPILE_STATE.update(running=0, closing=False)


atexit.register(wait_for_compiles)
os.register_at_fork(after_in_child=_fresh_compile_state)


class _ShuttingDown(Exception):
    """A compile asked for while the process shuts down (its caller was interrupted)."""


def interruptible(compile_: Callable[[], _T]) -> _T:
    """``compile_()`` (a long call that releases the GIL: MuJoCo compiling a user's file) in a
    thread of its own while the main thread waits, so that SIGINT and SIGTERM end the command
    within moments (a 5 MB MJCF of 60,000 bodies compiled for 20 s with the signal held); off
    the main thread it simply runs. Either way it holds :data:`MUJOCO_COMPILING` (no fork
    while MuJoCo compiles)."""
    if threading.current_thread() is not threading.main_thread():
        with MUJOCO_COMPILING:
            return compile_()
    out: list[Any] = []

    def run() -> None:
        with _COMPILES:
            if _COMPILE_STATE["closing"]:
                out.append(_ShuttingDown("the process is shutting down"))
                return
            _COMPILE_STATE["running"] += 1
        try:
            with MUJOCO_COMPILING:
                out.append(compile_())
        except BaseException as e:  # noqa: BLE001 -- handed to the caller below
            out.append(e)
        finally:
            with _COMPILES:
                _COMPILE_STATE["running"] -= 1
                _COMPILES.notify_all()

    t = threading.Thread(target=run, name="dualarm-mjcf-compile", daemon=True)
    t.start()
    while t.is_alive():
        t.join(0.1)  # a signal's handler runs here, between the waits
    if isinstance(out[0], BaseException):
        raise out[0]
    result: _T = out[0]
    return result


def worker_count(n: int, flag: str = "--jobs") -> int:
    """A ``--jobs`` or ``--threads`` value checked: at least 1 (else bad input, naming the
    flag), at most the CPUs this process may run on; a larger one is clamped to them and said
    on stderr (more workers than cores only add memory: 40 workers were 0.8 GB)."""
    if n < 1:
        from dualarm.errors import ValidationError

        raise ValidationError(f"{flag} = {n}: need at least 1")
    cpus = len(os.sched_getaffinity(0))
    if n > cpus:
        print(f"dualarm: {flag} {n}: {cpus} CPUs available here, using {cpus}", file=sys.stderr)
        return cpus
    return n


def run_bounded(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    jobs: int,
    on_result: Callable[[Any], object],
    threads: bool = False,
) -> None:
    """Run ``fn(task)`` for every task in ``jobs`` worker processes (``threads``: threads of
    this process, each task's own MuJoCo runs kept in its thread), at most ``4 x jobs`` in
    flight, calling ``on_result(result)`` in completion order. On Ctrl-C the threads' native
    runs are cancelled (:func:`dualarm._core.cancel`)."""
    from dualarm.parallel import wait  # the main thread's handlers run while it waits

    it = iter(tasks)
    window = 4 * max(jobs, 1)
    ex: cf.Executor
    submit: Callable[[Any], cf.Future[Any]]
    if threads:
        from dualarm.parallel import cancel_and_wait, in_serial

        ex = cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="dualarm-sample")
        submit = lambda task: ex.submit(in_serial, fn, task)  # noqa: E731
    else:
        ex = cf.ProcessPoolExecutor(max_workers=jobs, initializer=init_worker)
        submit = lambda task: ex.submit(fn, task)  # noqa: E731
    with ex:
        pending: set[Any] = set()
        try:
            # the first window is submitted with SIGINT and SIGTERM held: the process pool
            # forks its workers in these calls, and a signal that came in the middle of a fork
            # was lost (the sweep then ran all its samples); held, it is raised here once every
            # worker is registered, and the pool is killed below
            with deferred_signals():
                for task in it:
                    pending.add(submit(task))
                    if len(pending) >= window:
                        break
            while pending:
                done, pending = wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    on_result(fut.result())
                    for task in it:
                        pending.add(submit(task))
                        break
        except BaseException:
            for fut in pending:
                fut.cancel()
            if threads:
                cancel_and_wait(lambda: ex.shutdown(wait=True, cancel_futures=True))
            else:
                assert isinstance(ex, cf.ProcessPoolExecutor)
                kill_pool(ex)
            raise


def kill_pool(ex: cf.ProcessPoolExecutor) -> None:
    """Stop a process pool now: cancel what has not started, SIGKILL the workers (a sample in
    flight is lost, never waited for: an interrupted command ends within seconds whatever the
    samples' length) and reap them, so none is left behind."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError):
            pass
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(5)
        except (OSError, ValueError, AssertionError):
            pass


class deferred_signals:  # noqa: N801 (a context manager used as a statement)
    """``with deferred_signals():`` SIGINT and SIGTERM that arrive inside are held until the
    block ends, then handled as they would have been (KeyboardInterrupt, or the CLI's SIGTERM
    handler): a report being written is finished first, so an interruption never loses what
    was already computed. Outside the main thread it does nothing (only the main thread
    handles signals)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self) -> Self:
        import threading

        self.got: list[int] = []
        self.old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self.old[s] = signal.signal(s, lambda n, f: self.got.append(n))
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self.old.items():
            signal.signal(s, h)
        if self.got and exc[0] is None:
            n = self.got[0]
            h = self.old.get(n)
            if callable(h):
                h(n, None)
            raise KeyboardInterrupt


#: Seconds to wait for a Dask scheduler before a named error.
SCHEDULER_TIMEOUT_S = 5


def run_tasks(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    keep: Callable[[Any], None],
    jobs: int = 1,
    threads: int = 1,
    scheduler: str | None = None,
    say: Callable[[str], None] = lambda msg: None,
) -> None:
    """``keep(fn(task))`` for every task, in completion order: on the Dask ``scheduler``
    (``tcp://HOST:PORT``; the tasks and ``fn`` are pickled to its workers, which must see the
    files a task names; a scheduler that does not answer within :data:`SCHEDULER_TIMEOUT_S`
    is bad input, named), else in ``threads`` threads of this process, else in ``jobs``
    worker processes (:func:`run_bounded`), else here, one after another. Ctrl-C cancels
    what is in flight (on a cluster too) and raises :class:`KeyboardInterrupt` here."""
    if scheduler:
        from dask.distributed import Client, as_completed

        from dualarm.errors import ValidationError

        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError) as e:
            raise ValidationError(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{SCHEDULER_TIMEOUT_S} s ({type(e).__name__})"
            ) from None
        with client:
            if _has_dashboard(client):
                say(f"[sweep] Dask dashboard: {client.dashboard_link}")
            futs = client.map(fn, list(tasks), pure=False)
            try:
                for fut in as_completed(futs):
                    keep(fut.result())
            except BaseException:
                client.cancel(futs, force=True)  # the cluster stops them too
                raise
    elif threads > 1:
        run_bounded(fn, tasks, threads, keep, threads=True)
    elif jobs <= 1:
        for t in tasks:
            keep(fn(t))
    else:
        run_bounded(fn, tasks, jobs, keep)


def _has_dashboard(client: Any) -> bool:
    """Whether the scheduler's dashboard answers at ``client.dashboard_link`` (HTTP 200 within
    2 s). The scheduler's ``services`` list a dashboard port even when it was started with
    ``--no-dashboard`` or without bokeh (then the port answers 404), so the link is asked."""
    import urllib.request

    try:
        with urllib.request.urlopen(client.dashboard_link, timeout=2.0) as r:
            result: bool = r.status == 200
            return result
    except Exception:  # noqa: BLE001 -- no link rather than a wrong one
        return False
