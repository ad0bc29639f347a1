"""Independent MuJoCo runs in threads of one process.

The native loop (:func:`dualarm._core.mujoco_run`) releases the GIL, so runs that share
nothing (each its own ``MjData``) go on in parallel threads: the suite's reruns of a scenario,
the L2 open-loop plays and the samples of ``dualarm sweep --threads``. Results do not depend on
the number of threads: each run is the same deterministic computation whichever thread does it
(tested).

The number of threads is ``DUALARM_THREADS`` if set, else the CPUs this process may use. Inside
a sample that already runs in a thread of its own (:func:`serial`), the work stays in that
thread (no nested pools). Ctrl-C in the main thread cancels the runs going on in the others
(:func:`dualarm._core.cancel`): they stop at their next poll and the interrupt propagates.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from dualarm import _core

T = TypeVar("T")

_LOCAL = threading.local()


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def threads() -> int:
    """Threads :func:`run_all` may use here: 1 inside :func:`serial`, else ``DUALARM_THREADS``
    (an integer >= 1) or :func:`available_cpus`."""
    if getattr(_LOCAL, "serial", False):
        return 1
    v = os.environ.get("DUALARM_THREADS", "").strip()
    if v:
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n < 1:
            from dualarm.errors import ValidationError

            raise ValidationError(f"DUALARM_THREADS={v!r}: expected an integer >= 1")
        return n
    return available_cpus()


@contextlib.contextmanager
def serial() -> Iterator[None]:
    """Within the block, :func:`run_all` in this thread runs its calls one after another."""
    old = getattr(_LOCAL, "serial", False)
    _LOCAL.serial = True
    try:
        yield
    finally:
        _LOCAL.serial = old


def in_serial(fn: Callable[..., T], *args: object) -> T:
    """``fn(*args)`` with :func:`run_all` in this thread serial: the body of a worker thread
    (its own runs stay in it; no nested pools)."""
    with serial():
        return fn(*args)


#: Called by :func:`cancel_and_wait` before it waits: what else must stop for the runs to end
#: (the controller hosts' :func:`dualarm.isolation.kill_all`, registered when that module is
#: imported; before, no host exists).
_ON_CANCEL: list[Callable[[], object]] = []


def on_cancel(hook: Callable[[], object]) -> None:
    """Have :func:`cancel_and_wait` call ``hook()`` (once per registration)."""
    if hook not in _ON_CANCEL:
        _ON_CANCEL.append(hook)


def cancel_and_wait(wait: Callable[[], object]) -> None:
    """Stop the native runs going on in this process's worker threads at their next poll
    (:func:`dualarm._core.cancel`) and ``wait()`` for the threads to end; runs are allowed
    again afterwards, however the wait ends."""
    _core.cancel(True)
    for hook in _ON_CANCEL:
        hook()  # a run waiting on a controller's host would not see the cancel flag
    try:
        wait()
    finally:
        _core.cancel(False)


def wait(
    futs: Iterable[cf.Future[Any]], return_when: str = cf.ALL_COMPLETED
) -> tuple[set[cf.Future[Any]], set[cf.Future[Any]]]:
    """``concurrent.futures.wait`` in slices of 0.1 s, so that this thread (the main one)
    runs the signal handlers between them: a process-directed SIGINT or SIGTERM that the
    kernel hands to a worker thread does not wake a blocked wait of the main thread, whose
    handler would then run only once every run in flight had ended."""
    futs = set(futs)
    while True:
        done, pending = cf.wait(futs, timeout=0.1, return_when=return_when)
        if not pending or (done and return_when == cf.FIRST_COMPLETED):
            return done, pending


def run_all(fns: list[Any], workers: int | None = None) -> list[Any]:
    """Call every ``fn()`` of ``fns``, in up to ``workers`` threads (default :func:`threads`),
    and return their results in the order given. The first exception (in that order) is
    raised once every call has ended; Ctrl-C cancels the native runs still going on."""
    fns = list(fns)
    n = threads() if workers is None else max(1, int(workers))
    if n <= 1 or len(fns) <= 1:
        return [fn() for fn in fns]
    with cf.ThreadPoolExecutor(max_workers=min(n, len(fns)), thread_name_prefix="dualarm") as ex:
        futs = [ex.submit(in_serial, fn) for fn in fns]
        try:
            wait(futs)
        except BaseException:
            for f in futs:
                f.cancel()
            cancel_and_wait(lambda: cf.wait(futs))
            raise
        return [f.result() for f in futs]
