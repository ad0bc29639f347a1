"""MuJoCo's warning handler for every MuJoCo run of dualarm, planar and 3-D: imported by
whatever compiles or steps a MuJoCo model (the planar plant, the 3-D arm reader), it keeps the
text of each warning for the error that names it, prints nothing, and so MuJoCo never writes
``MUJOCO_LOG.TXT`` into the user's working folder (its default handler does). A handler of the
user's own, set before, is left in place."""

from __future__ import annotations

import threading

import mujoco

#: The text of the last MuJoCo warning of each thread (what MuJoCo would print and log):
#: MuJoCo calls the handler on the thread that raised the warning.
_WARNING_TEXT = threading.local()


def _on_mujoco_warning(msg: str) -> None:
    """MuJoCo's warning handler while the harness runs: keep the text for the named error
    (:meth:`MujocoPlant.guard` sees the warning counter); nothing is printed, and MuJoCo does
    not write ``MUJOCO_LOG.TXT`` into the user's working folder."""
    _WARNING_TEXT.text = str(msg).strip()


def take_warning_text() -> str:
    """The last warning's text of this thread as ``": text"`` (``""`` if none), cleared."""
    text = getattr(_WARNING_TEXT, "text", None)
    _WARNING_TEXT.text = None
    return f": {text}" if text else ""


if mujoco.get_mju_user_warning() is None:  # a handler of the user's own is left in place
    mujoco.set_mju_user_warning(_on_mujoco_warning)
