"""Where the package's own data lives, found through ``importlib.resources`` so that a checkout,
an editable install and a wheel installed anywhere resolve the same files.

- ``MODELS``: the shipped model and scenario files (``dualarm/models/*.json``; the repository's
  ``models/`` is a link to it, one copy).
- ``TOLERANCES_FILE``, ``RANGES_FILE``: the gate's budgets and the sweep's perturbation ranges.
- ``default_out(kind, name)``: the default output folder, ``./reports/<name>`` below the current
  working directory (never inside the installed package).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def package_file(*parts: str) -> Path:
    """The path of a file shipped inside the ``dualarm`` package."""
    return Path(os.fspath(files("dualarm").joinpath(*parts)))


MODELS = package_file("models")
TOLERANCES_FILE = package_file("tolerances.json")
RANGES_FILE = package_file("sweep_ranges.json")


def default_out(name: str) -> Path:
    """The default report folder of a run called ``name``: ``reports/<name>`` in the cwd."""
    return Path("reports") / name
