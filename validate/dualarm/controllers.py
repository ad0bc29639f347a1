"""Bring your own controller: the Python protocol, loading ``module:Class``, and running it on
both plants through the same checks as the built-in controllers.

The protocol (:class:`ControllerProtocol`): a class constructed with the :class:`Scenario`
(``Class(scenario)``), with ``step(t, x, v, F) -> tau`` and optionally ``reset()``:

- ``t``: time, s; ``x = [q_1, q_2, phi]`` (joint angles, rad; object pose x, y in m, theta in
  rad); ``v = [q_dot_1, q_dot_2, phi_dot]`` (per s); ``F = [f1x, f1y, f2x, f2y]``: the force
  each arm exerts on the object, world frame, N (a rigid grasp: ``[f1x, f1y, n1, f2x, f2y,
  n2]``, with each contact's moment, N m), measured with the previous period's torque; a 3-D
  scene: the same protocol with its sizes (:class:`dualarm.spatial.scene_control.SpatialSetup`);
- returns ``tau``: the stacked joint torques ``n_1 + n_2``, N m (held over the period).

The Rust core runs it (``dualarm.Controller(scenario, python=obj)``), on the Rust plant through
the same runner as RAC and impedance (``dualarm.simulate(s, controller=...)``) and on MuJoCo
through the same loop (``run_mujoco(s, controller=...)``); each step's diagnostics (``V_I,
e, n_dot, w`` ...) are computed by the core's observer, so the trace has every field and L3
and L4 apply unchanged (L4 without the claims of the paper's null motion, which a controller
of your own does not make). An exception in ``step`` ends the run with a ``failure`` that
names it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dualarm._core import Controller, Scenario
    from dualarm.spatial.scene_control import SpatialSetup


import importlib
import importlib.util
import json
import sys
from os import PathLike
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from dualarm.errors import ValidationError


@runtime_checkable
class ControllerProtocol(Protocol):
    """What ``--controller module:Class`` and ``controller=`` accept (module doc)."""

    def step(self, t: float, x: np.ndarray, v: np.ndarray, F: np.ndarray) -> np.ndarray:  # noqa: N803
        """Stacked joint torques (N m) for the state and sensor forces."""
        ...


def is_library(spec: str) -> bool:
    """Whether ``spec`` names a compiled controller library (``path/libname.so``, ``.so.N``,
    ``.dylib``) rather than a Python ``module:Class``."""
    name = Path(spec).name
    return ":" not in spec and (name.endswith((".so", ".dylib")) or ".so." in name)


class Library:
    """A compiled controller library (C ABI, ``include/dualarm_controller.h``;
    ``docs/compiled_controllers.md``), loaded and checked (:func:`load_controller`).

    Called with a run's scenario (a :class:`Scenario`, or a 3-D :class:`SpatialSetup`) it
    creates one controller stepped from Python (``dualarm._core.CompiledController``: what the
    isolation host of ``--controller lib.so`` runs). Given as ``controller=`` to
    :func:`dualarm.simulate` or to a MuJoCo run, it runs in this process on the core's loop,
    without Python per period: the trusted path (``--in-process``), nothing protects the
    process from the library."""

    def __init__(self, path: str | PathLike[str]) -> None:
        from dualarm._core import ControllerLibrary

        self.path = str(path)
        try:
            self.core = ControllerLibrary(self.path)
        except ValueError as e:
            raise ValidationError(f"--controller {e}") from None

    def __call__(self, scenario: Scenario | SpatialSetup) -> Any:
        from dualarm._core import Scenario

        if not isinstance(scenario, Scenario):  # a 3-D SpatialSetup
            doc = scene_document(scenario.scene)
            return self.core.spatial(
                tuple(scenario.joints),
                scenario.wrench == 12,
                scenario.dt,
                json.dumps(scenario.scenario),
                *doc,
            )
        return self.core.planar(scenario)

    def __repr__(self) -> str:
        return f"Library({self.path!r})"


def scene_document(scene: Any) -> tuple[str | None, str | None]:
    """A 3-D scene's document and path for a compiled controller's ``create``: the scene
    file's JSON with each ``arms[i].file`` resolved to the absolute path the harness reads
    (``pkg:`` and relative names resolved as :func:`dualarm.spatial.scene3d.resolve` does);
    both None for a scene built in code."""
    f = getattr(scene, "file", None)
    if f is None:
        return None, None
    from dualarm.inputs import read_json

    doc = read_json(Path(f), "scene file")
    for arm, resolved in zip(doc["arms"], scene.files, strict=True):
        arm["file"] = str(Path(resolved).resolve())
    return json.dumps(doc), str(Path(f).resolve())


def include_dir() -> Path:
    """The folder holding ``dualarm_controller.h``, the C ABI of a compiled controller (package
    data of the installed package): ``cc -I$(python -c "import dualarm;
    print(dualarm.include_dir())") ...``."""
    return Path(__file__).parent / "include"


def load_controller(path: str | PathLike[str]) -> Library:
    """The compiled controller library at ``path``, loaded in this process and checked (a
    shared library for this machine exporting ``dualarm_controller`` of ABI version 1, with
    ``create``, ``step`` and ``destroy``; a :class:`ValidationError` naming the file and what
    was expected otherwise). Pass it as ``controller=`` wherever a controller of your own is
    accepted; it then runs in this process (trust it as your own code)."""
    return Library(path)


#: What ``--controller`` takes.
EXPECTED = "expected module:Class, file.py:Class or a compiled library path/libname.so"


def load(spec: str) -> Any:
    """The controller class named by ``module:Class`` (an importable module) or
    ``path/to/file.py:Class``, or the :class:`Library` of a compiled ``path/libname.so``; a
    :class:`ValidationError` naming the spec when it cannot be found or has no ``step``."""
    if is_library(spec):
        return Library(spec)
    if ":" not in spec:
        raise ValidationError(f"--controller {spec}: {EXPECTED}")
    mod_name, _, cls_name = spec.rpartition(":")
    try:
        if mod_name.endswith(".py"):
            path = Path(mod_name)
            if not path.is_file():
                raise FileNotFoundError(2, "No such file", str(path))
            name = f"dualarm_user_{path.stem}"
            sp = importlib.util.spec_from_file_location(name, path)
            if sp is None or sp.loader is None:
                raise ImportError(f"{path}: not a Python module")
            module = importlib.util.module_from_spec(sp)
            sys.modules[name] = module
            sp.loader.exec_module(module)
        else:
            module = importlib.import_module(mod_name)
    except (ImportError, OSError, SyntaxError) as e:
        raise ValidationError(f"--controller {spec}: cannot import {mod_name}: {e}") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise ValidationError(f"--controller {spec}: {mod_name} has no {cls_name}")
    if not callable(getattr(cls, "step", None)):
        raise ValidationError(f"--controller {spec}: {cls_name} has no method step(t, x, v, F)")
    result: type = cls
    return result


def as_scenario(scenario: Scenario | str | Path) -> Scenario:
    """A :class:`dualarm.Scenario` from a scenario object or a path to a scenario file."""
    from dualarm._core import Scenario, load_scenario

    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(Path(scenario))


def instance(controller: Any, scenario: Scenario | SpatialSetup) -> Any:
    """The controller object for one run: ``controller`` itself when it already has ``step``
    (an instance), else ``controller(scenario)`` (a class or factory)."""
    if isinstance(controller, type) or not callable(getattr(controller, "step", None)):
        return controller(scenario)
    return controller


def with_user_diagnostics(tr: dict[str, Any], source: Any) -> dict[str, Any]:
    """``tr`` with your compiled controller's own diagnostics, when it records some
    (``dualarm_controller_api.diagnostics``): ``user`` (one row per row of the trace, a column
    per name) and ``user_names``. ``source``: the run's :class:`dualarm.Controller`, or the
    object stepped by :func:`dualarm.simulate`."""
    get = getattr(source, "user_diagnostics", None)
    got = get(len(tr["t"])) if callable(get) else None
    if got is not None:
        names, values = got
        tr["user"], tr["user_names"] = np.asarray(values, dtype=np.float64), list(names)
    return tr


def core_controller(scenario: Scenario, controller: Any = None, record: bool = False) -> Controller:
    """The :class:`dualarm.Controller` a MuJoCo loop steps: the scenario's own, or
    ``controller`` (yours, class or instance) run by the Rust core with its observer."""
    from dualarm._core import Controller

    if controller is None:
        return Controller(scenario, record)
    if isinstance(controller, Library):
        return Controller(scenario, record, library=controller.core)
    return Controller(scenario, record, python=instance(controller, scenario))
