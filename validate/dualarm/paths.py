"""Where the package's own data lives, found through ``importlib.resources`` so that a checkout,
an editable install and a wheel installed anywhere resolve the same files.

- ``MODELS``: the shipped model and scenario files (``dualarm/models/*.json``; the repository's
  ``models/`` is a link to it, one copy).
- ``TOLERANCES_FILE``, ``RANGES_FILE``, ``RANGES_RIGID_FILE``: the gate's budgets and the
  sweep's perturbation ranges (the point grasp's, the rigid grasp's).
- ``scenario_path(arg)``: a scenario file, or the name of a shipped one (``paper_rac``), so
  the installed command runs the paper scenarios without a checkout.
- ``display_path(path)``: a path as a report stores it (relative to the cwd, or the file name).
- ``default_out(name)``: the default output folder, ``./reports/<name>`` below the current
  working directory (never inside the installed package).
"""

from __future__ import annotations

import os
from importlib.resources import files
from os import PathLike
from pathlib import Path


def package_file(*parts: str) -> Path:
    """The path of a file shipped inside the ``dualarm`` package."""
    return Path(str(files("dualarm").joinpath(*parts)))


MODELS = package_file("models")
TOLERANCES_FILE = package_file("gate", "tolerances.json")
RANGES_FILE = package_file("tools", "sweep_ranges.json")
#: The sweep's default ranges for a base model with the rigid grasp.
RANGES_RIGID_FILE = package_file("tools", "sweep_ranges_rigid.json")


def scenario_path(arg: str | Path) -> Path:
    """A scenario given on the command line: the file when it exists, else the shipped
    scenario of that name, planar or 3-D (``paper_rac``, ``paper_rac.json``,
    ``two_pandas_box_point_rac``), else the path as given (the loader then names it as
    missing)."""
    p = Path(arg)
    if p.exists():
        return p
    for cand in (MODELS / p.name, MODELS / f"{p.name}.json", MODELS / "scenes" / p.name,
                 MODELS / "scenes" / f"{p.name}.json"):  # fmt: skip
        if p.parent == Path(".") and cand.is_file():
            return cand
    return p


def display_path(path: str | PathLike[str]) -> str:
    """A path as a report stores it: relative to the working folder when inside it, else its
    file name (a report never needs the path, the contents are embedded, and it must not
    carry the machine's folders)."""
    p = Path(os.path.abspath(str(path)))  # links kept: models/ stays models/
    try:
        return str(p.relative_to(Path(os.path.abspath(os.getcwd()))))
    except (ValueError, OSError):
        return p.name


def default_out(name: str) -> Path:
    """The default report folder of a run called ``name``: ``reports/<name>`` in the cwd."""
    return Path("reports") / name
