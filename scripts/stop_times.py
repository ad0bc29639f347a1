"""How long each command takes from SIGTERM or SIGINT to its exit: the 5 s promise measured.

Each command is started, signalled as soon as its own progress shows its work under way (the
state the stop tests wait for), and timed from the signal to the exit; each (command, signal)
pair repeats ``--repeats`` times. Prints one row per pair: the exit codes seen, the median and
the largest time, and whether every run kept the promise (exit 130 within 5 s). Run it beside
a CPU hog to see the promise under load::

    python scripts/stop_times.py --repeats 10 --hog 1

Exit 0 when every run kept the promise, 1 when one did not.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PROMISE_S = 5.0
MODELS = Path(__file__).resolve().parents[1] / "models"


def _short(folder: Path) -> str:
    """The paper RAC scenario cut to 0.3 s (samples and cases of about a second)."""
    doc = json.loads((MODELS / "paper_rac.json").read_text())
    doc.update(t_end=0.3, model=str(MODELS / "paper.json"))
    doc["trajectory"] = dict(doc["trajectory"], duration=0.3)
    (folder / "short.json").write_text(json.dumps(doc))
    return str(folder / "short.json")


def commands(folder: Path) -> dict[str, tuple[list[str], str]]:
    """Each command measured: its arguments and the progress that shows its work under way."""
    rac = str(MODELS / "paper_rac.json")
    pd = MODELS.parent / "examples" / "pd_controller.py"
    return {
        "validate": (["validate", "--out", "r"], r"\[run\] "),
        "validate --controller": (
            ["validate", "--scenario", rac, "--controller", f"{pd}:PDInternalForce", "--out", "r"],
            r"\[run\] ",
        ),
        "sweep --jobs 1": (
            ["sweep", rac, "--samples", "50", "--jobs", "1", "--out", "s"],
            r"\b0/50\b",
        ),
        "sweep --jobs 2": (
            ["sweep", rac, "--samples", "50", "--jobs", "2", "--out", "s"],
            r"\b0/50\b",
        ),
        "sweep --threads 2": (
            ["sweep", rac, "--samples", "50", "--threads", "2", "--out", "s"],
            r"\b0/50\b",
        ),
        "sensitivity --jobs 2": (
            [
                "sensitivity",
                "--scenario",
                _short(folder),
                "--classes",
                "link mass,K_stiff",
                "--jobs",
                "2",
                "--out",
                "n",
            ],
            r"\[sensitivity\] ",
        ),
        "bench": (["bench", "--repeats", "3", "--json", "b.json"], r"\[bench\] repeat 1/"),
    }


def stop_once(argv: list[str], pattern: str, sig: int, cwd: Path) -> tuple[int, float]:
    """Start ``dualarm argv`` in ``cwd``, send ``sig`` when its stderr matches ``pattern``;
    the exit code and the seconds from the signal to the exit."""
    p = subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", *argv],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert p.stderr is not None
    err, seen = bytearray(), threading.Event()

    def read() -> None:
        assert p.stderr is not None
        while chunk := p.stderr.read1(4096):
            err.extend(chunk)
            if re.search(pattern, err.decode(errors="replace")):
                seen.set()
        seen.set()

    threading.Thread(target=read, daemon=True).start()
    if not seen.wait(600):
        p.kill()
        raise SystemExit(f"{argv[0]}: no progress matching {pattern!r} in 600 s")
    t0 = time.perf_counter()
    p.send_signal(sig)
    try:
        p.wait(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    return p.returncode, time.perf_counter() - t0


def _hog() -> None:
    while True:
        pass


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--hog", type=int, default=0, help="busy processes beside the commands")
    ap.add_argument("--only", help="the command names to measure, comma-separated")
    args = ap.parse_args()
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(args.hog)]
    for h in hogs:
        h.start()
    ok = True
    try:
        with tempfile.TemporaryDirectory(prefix="dualarm-stop-") as tmp:
            base = Path(tmp)
            cmds = commands(base)
            names = args.only.split(",") if args.only else list(cmds)
            print(f"{'command':24s} {'signal':7s} exits      median    max  (promise 5 s)")
            for name in names:
                argv, pattern = cmds[name]
                for sig in (signal.SIGTERM, signal.SIGINT):
                    codes, times = [], []
                    for _ in range(args.repeats):
                        cwd = Path(tempfile.mkdtemp(dir=base))  # a folder of each run's own
                        rc, dt = stop_once(argv, pattern, sig, cwd)
                        codes.append(rc)
                        times.append(dt)
                    kept = all(c == 130 for c in codes) and max(times) < PROMISE_S
                    ok &= kept
                    seen = ",".join(str(c) for c in sorted(set(codes)))
                    print(
                        f"{name:24s} {signal.Signals(sig).name:7s} {seen:10s} "
                        f"{statistics.median(times):6.2f} {max(times):6.2f}  "
                        f"{'kept' if kept else 'BROKEN'}",
                        flush=True,
                    )
    finally:
        for h in hogs:
            h.terminate()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
