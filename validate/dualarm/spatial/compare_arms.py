"""``dualarm compare-arms A B --hand NAME``: two descriptions of one arm (the maker's URDF and
a simulation MJCF, two versions of one file) compared by their dynamics, and what differs
named.

Both files are read by :func:`dualarm.spatial.arms.load_arm` and evaluated by the Rust core on the
same random states (``q`` within A's joint ranges, ``q_dot`` normal): the mass matrix ``M(q)``
and the bias ``h(q, q_dot)`` with gravity, in joint space, so the two need no common frame
convention (only the same joints in the same order, and the same direction of gravity relative
to their bases). Each difference is relative to the quantity's scale; beyond ``--rtol`` the
files differ (exit 1).

What differs is named by the suspects method of ``validate``: for every parameter of A (each
carried body's mass, centre of mass and principal moments of inertia, its offset from its
parent; each joint's armature, damping and anchor), the finite-difference sensitivity of the
stacked ``(M, h)`` over the states; the difference B - A is fitted by each one alone
(:func:`dualarm.gate.localize.rank`), and the parameters are ranked by the share of the difference
they explain, each with the value that B's dynamics imply. Parameters that explain it equally
(:data:`TIE`) are reported together: joint-space dynamics cannot distinguish them. A change
that leaves the dynamics unchanged (the first link's mass when its centre of mass sits on a
vertical joint axis) is no difference at all: the files then compare equal.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm.spatial.arms import Arm3

import copy
import math

import numpy as np

from dualarm.gate.checks import Check
from dualarm.gate.localize import STEP, Param, rank

#: The states compared (the suspects' fit uses the same ones).
STATES = 40
#: Suspects whose explained share is within this of the best are tied: the joint-space
#: dynamics cannot tell them apart (on the Panda: the first link's centre of mass x and y, its
#: inertia about joint 1 and joint 1's armature all only add to ``M_11``).
TIE = 1e-6


def _quantities(arm: Arm3, states: Iterable[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """``M`` (flattened) and ``h`` at each of ``states``, in order."""
    return [x for q, qd in states for x in (arm.mass_matrix(q).ravel(), arm.bias(q, qd))]


def _signature(arm: Arm3, states: Iterable[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """``M`` and ``h`` over ``states``, stacked (the vector the suspects fit)."""
    return np.concatenate(_quantities(arm, states))


def _signature_scaled(
    arm: Arm3, states: Iterable[tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_signature` and per entry the scale of its quantity (max |M|, max |h|, or 1)."""
    out = _quantities(arm, states)
    scale = [np.full(x.size, max(1.0, float(np.abs(x).max()))) for x in out]
    return np.concatenate(out), np.concatenate(scale)


def parameters(params: dict[str, Any]) -> list[tuple[Param, tuple[Any, ...]]]:
    """A's parameters the suspects consider: ``(Param, where)`` with ``where`` the key and
    indices in the core's keyword arguments."""
    out: list[tuple[Param, tuple[Any, ...]]] = []
    for b, name in enumerate(params["body_names"]):
        mass = params["body_mass"][b]
        if mass <= 0:
            continue
        out.append((Param(f"{name} mass", (), mass, "kg", max(mass, 0.01)), ("body_mass", b)))
        for k, axis in enumerate("xyz"):
            v = params["body_ipos"][b][k]
            out.append(
                (Param(f"{name} com {axis}", (), v, "m", max(abs(v), 0.1)), ("body_ipos", b, k))
            )
        for k in range(3):
            v = params["body_inertia"][b][k]
            out.append(
                (
                    Param(f"{name} inertia {k + 1}", (), v, "kg m^2", max(v, 1e-4)),
                    ("body_inertia", b, k),
                )
            )
        for k, axis in enumerate("xyz"):
            v = params["body_pos"][b][k]
            out.append(
                (Param(f"{name} offset {axis}", (), v, "m", max(abs(v), 0.1)), ("body_pos", b, k))
            )
    for j, name in enumerate(params["joint_names"]):
        for key, unit, floor in (
            ("joint_armature", "kg m^2", 0.01),
            ("joint_damping", "N m s/rad", 0.01),
        ):
            v = params[key][j]
            label = key.split("_")[1]
            out.append((Param(f"{name} {label}", (), v, unit, max(v, floor)), (key, j)))
    return out


def _set(params: dict[str, Any], where: tuple[Any, ...], delta: float) -> dict[str, Any]:
    p = copy.deepcopy(params)
    if len(where) == 2:
        p[where[0]][where[1]] += delta
    else:
        p[where[0]][where[1]][where[2]] += delta
    return p


class Suspects:
    """The suspects of an arm ``A`` (its core parameters ``params``) on ``states``: A's
    stacked ``(M, h)`` and, per parameter, its finite-difference sensitivity, computed once;
    :meth:`explain` fits a target's difference from A with each parameter alone."""

    def __init__(
        self,
        params: dict[str, Any],
        hand: str,
        kind: str,
        info: dict[str, Any],
        states: Iterable[tuple[np.ndarray, np.ndarray]],
    ) -> None:
        from dualarm.spatial.arms import build

        self.states = list(states)
        arm = build(params, hand, kind, info)
        self.sig, self.scale = _signature_scaled(arm, self.states)
        n = arm.n
        self.mask_m = np.tile(np.r_[np.ones(n * n, bool), np.zeros(n, bool)], len(self.states))
        self.cols, self.params = {}, []
        for prm, where in parameters(params):
            arm_p = build(_set(params, where, STEP * prm.scale), hand, kind, info)
            self.cols[prm.label] = (_signature(arm_p, self.states) - self.sig) / self.scale / STEP
            self.params.append(prm)

    def explain(self, target: np.ndarray) -> dict[str, Any]:
        """``target``: stacked ``(M, h)`` over the same states (another arm's
        :func:`_signature`, or MuJoCo's). Per quantity the largest relative difference from A,
        the ranked suspects (the value each implies is the target's) and the tied best."""
        r = (target - self.sig) / self.scale
        worst = {
            "M": float(np.abs(r[self.mask_m]).max()),
            "h": float(np.abs(r[~self.mask_m]).max()),
        }
        ranked = rank(r, self.cols, self.params, top=10) if float(r @ r) > 0 else []
        best = ranked[0]["explained"] if ranked else 0.0
        tied = [s["parameter"] for s in ranked if best - s["explained"] <= TIE]
        return {"worst": worst, "suspects": ranked, "tied": tied}


def print_suspects(res: dict[str, Any], ours: str, theirs: str) -> None:
    """The ranked suspects of :meth:`Suspects.explain` (the first five), and the tied ones:
    ``suspect 1: link4 mass: A 2 kg, B's dynamics imply 2.02 (+1.00 %), explains 100.0 %``."""
    if len(res["tied"]) > 1:
        print(
            "the dynamics cannot tell these apart (each explains the difference alone): "
            + ", ".join(res["tied"])
        )
    for k, sp in enumerate(res["suspects"][:5], start=1):
        print(
            f"suspect {k}: {sp['parameter']}: {ours} {sp['model']:.6g} {sp['unit']}, {theirs} "
            f"imply {sp['mujoco']:.6g} ({sp['relative'] * 100:+.2f} %), explains "
            f"{sp['explained'] * 100:.1f} %"
        )


def compare_models(
    m_a: mujoco.MjModel,
    m_b: mujoco.MjModel,
    hand: str,
    hand_b: str | None = None,
    count: int = STATES,
    seed: int = 0,
    sources: tuple[str, str] = ("A", "B"),
    suspects: Suspects | None = None,
) -> dict[str, Any]:
    """:func:`compare` of two compiled models (``suspects``: A's, computed before on the
    same states, reused)."""
    from dualarm.errors import ValidationError
    from dualarm.spatial.arms import arm_params, build, random_states

    pa, kind_a, info_a = arm_params(m_a, hand, sources[0])
    arm_a = build(pa, hand, kind_a, info_a)
    pb, kind_b, info_b = arm_params(m_b, hand_b or hand, sources[1])
    arm_b = build(pb, hand_b or hand, kind_b, info_b)
    if arm_a.n != arm_b.n:
        raise ValidationError(
            f"{sources[0]} has {arm_a.n} joints to {hand!r}, {sources[1]} has {arm_b.n}: not "
            "one arm"
        )
    if suspects is None:
        suspects = Suspects(pa, hand, kind_a, info_a, random_states(arm_a, count, seed))
    res = suspects.explain(_signature(arm_b, suspects.states))
    return {**res, "arm_a": arm_a, "arm_b": arm_b}


def compare(
    file_a: str | PathLike[str],
    file_b: str | PathLike[str],
    hand: str,
    hand_b: str | None = None,
    count: int = STATES,
    seed: int = 0,
) -> dict[str, Any]:
    """The comparison of two arm files: per quantity the largest relative difference, and the
    ranked suspects (A's parameters that best explain B - A)."""
    from dualarm.spatial.arms import compile_model

    return compare_models(
        compile_model(file_a),
        compile_model(file_b),
        hand,
        hand_b,
        count,
        seed,
        sources=(str(file_a), str(file_b)),
    )


def cli(args: argparse.Namespace) -> int:
    """``dualarm compare-arms``: print the differences and the suspects; the exit code."""
    from dualarm.errors import ValidationError
    from dualarm.gate.checks import print_checks, summary, summary_line

    if not (args.rtol > 0 and math.isfinite(args.rtol)):
        raise ValidationError(f"--rtol = {args.rtol}: need a positive number")
    if not (1 <= args.states <= 10_000):
        raise ValidationError(f"--states = {args.states}: need 1..10000")
    res = compare(args.a, args.b, args.hand, args.hand_b, args.states, args.seed)
    label = f"{args.a} vs {args.b}"
    checks = [
        Check(
            f"compare-arms {k}",
            "L1",
            v,
            args.rtol,
            "1",
            label,
            f"max |B - A| / max(1, max |A|) over {args.states} states",
        )
        for k, v in res["worst"].items()
    ]
    print_checks(checks)
    if any(c.severity != "pass" for c in checks):
        print_suspects(res, "A", "B's dynamics")
    print(f"{label}: {summary_line(summary(checks))}")
    return 1 if summary(checks)["verdict"] == "fail" else 0
