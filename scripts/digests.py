"""Digests of what the validation suites produce, to show a refactor changes nothing.

``python scripts/digests.py write OUT.json DIR [DIR ...]`` hashes, for each report folder
``DIR`` (``reports/all``, ``reports/spatial``): every field of every trace file (``*.npz``:
name, dtype, shape and the SHA-256 of its bytes) and every check of ``report.json`` (name,
level, scenario, value, budget, floor, severity, detail, suspects). ``compare OLD.json
DIR [DIR ...]`` computes the same and lists every difference (exit 1 if any, 0 if none);
``--rename OLD=NEW,...`` first renames the old digests' trace fields (a field renamed on
purpose: its bits must still be the same).
Timings and dates are not digested: they change from run to run.

Compare on one machine: the traces were the same bits on both machines compared, but a few check
values computed by numpy from them can differ in the last bit between CPUs (its SIMD loops
reduce in another order). A committed digest file from another machine can then show those as
differences; the digests of the commit before, run on the same machine, are the baseline.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

CHECK_KEYS = ("value", "budget", "floor", "severity", "detail", "suspects", "na", "unit")


def _traces(folder: Path) -> dict[str, str]:
    out = {}
    for f in sorted(folder.glob("*.npz")):
        with np.load(f, allow_pickle=False) as z:
            for name in sorted(z.files):
                a = np.ascontiguousarray(z[name])
                h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
                h.update(a.tobytes())
                out[f"{f.name}:{name}"] = h.hexdigest()[:16]
    return out


def _checks(folder: Path) -> dict[str, object]:
    report = json.loads((folder / "report.json").read_text())
    out: dict[str, object] = {}
    for c in report["checks"]:
        # a scene's scenario is its file's path: its name only (the clone's folder differs)
        key = f"{Path(c.get('scenario') or '').name}|{c['level']}|{c['name']}"
        out[key] = {k: c.get(k) for k in CHECK_KEYS}
    return out


def digest(folders: list[str]) -> dict[str, object]:
    return {Path(d).name: {"traces": _traces(Path(d)), "checks": _checks(Path(d))} for d in folders}


def _diff(old: object, new: object, path: str, out: list[str]) -> None:
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            if k not in old:
                out.append(f"{path}{k}: new")
            elif k not in new:
                out.append(f"{path}{k}: missing")
            else:
                _diff(old[k], new[k], f"{path}{k}/", out)
    elif old != new:
        out.append(f"{path[:-1]}: {old!r} -> {new!r}")


def main(argv: list[str]) -> int:
    rename = ""
    if "--rename" in argv:
        i = argv.index("--rename")
        rename = argv[i + 1]
        argv = argv[:i] + argv[i + 2 :]
    if len(argv) < 3 or argv[0] not in ("write", "compare"):
        print(__doc__)
        return 2
    now = digest(argv[2:])
    if argv[0] == "write":
        Path(argv[1]).write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        n = sum(len(v["traces"]) + len(v["checks"]) for v in now.values())
        print(f"{argv[1]}: {n} digests")
        return 0
    old = json.loads(Path(argv[1]).read_text())
    for pair in rename.split(",") if rename else []:
        a, b = pair.split("=")
        for v in old.values():
            v["traces"] = {
                (k.rsplit(":", 1)[0] + ":" + b if k.rsplit(":", 1)[1] == a else k): h
                for k, h in v["traces"].items()
            }
    diffs: list[str] = []
    _diff({k: old[k] for k in now if k in old}, now, "", diffs)
    for d in diffs:
        print(d)
    n = sum(len(v["traces"]) + len(v["checks"]) for v in now.values())
    print(f"{n} digests compared, {len(diffs)} differ")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
