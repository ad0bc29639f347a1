"""Exception tree of dualarm, rooted at :class:`DualArmError`.

Errors raised by the Rust core arrive as these classes (the bindings import this module), with
the core's structured fields as attributes (``file``, ``path``, ``value``, ``reason``, ...).
Bad input subclasses :class:`ValueError`, so ``except ValueError`` also catches it.
"""

from __future__ import annotations

from os import PathLike


class DualArmError(Exception):
    """Base class of every dualarm error."""


class ModelError(DualArmError, ValueError):
    """A model or scenario file is unreadable, malformed, or has an invalid field.

    Attributes (when known): ``file``, ``path`` (JSON path such as ``arms[0].masses[1]``),
    ``value`` (the offending value as JSON text), ``reason``; ``line``/``column`` for bad JSON.
    """


class UnreachableError(DualArmError, ValueError):
    """The initial grasp cannot be reached; attributes ``arm`` and ``distance`` (m)."""


class NonFiniteError(DualArmError, ValueError):
    """A NaN or infinite value where a finite one is required; ``what`` and ``index``."""


class RangeError(DualArmError, ValueError):
    """A finite value beyond its documented plausibility bound (e.g. a 1e6 m sensor glitch);
    ``what``, ``index``, ``value``, ``bound``."""


class DimensionError(DualArmError, ValueError):
    """An array has the wrong shape or length; ``what``, ``expected``, ``got``."""


class SimulationError(DualArmError, RuntimeError):
    """A simulation left its valid region (non-finite state, MuJoCo warning); ``t`` in s."""


class ValidationError(DualArmError):
    """The validation harness was given an impossible request (unknown suite, bad option)."""


class InputError(DualArmError, ValueError):
    """An input file (tolerances, ranges, MJCF, report, trace) cannot be used: too large, not
    UTF-8, not JSON, a duplicate key, too deep, or not what it claims to be. ``file`` is the
    path, ``reason`` the cause; the message is ``"<file>: <reason>"``."""

    def __init__(self, file: str | PathLike[str], reason: str) -> None:
        super().__init__(f"{file}: {reason}")
        self.file = str(file)
        self.reason = reason
