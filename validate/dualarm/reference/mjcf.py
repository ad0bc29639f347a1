"""MuJoCo model (MJCF) generator: one XML text per variant, from a loaded :class:`dualarm.Model`.

The JSON model file stays the single source of truth; the XML is derived from it and the
committed copies under ``mjcf/`` are checked against this generator by a test. The harness
compiles a variant through :func:`compile_model` (the text parsed once into a ``mujoco.MjSpec``;
the contact variant calibrated by editing the spec) and reads the compiled model's elements
through :class:`dualarm.reference.elements.Elements`.

Variants (README, "Your own MJCF" and "The gate"):

``pads`` (the fidelity reference)
    The object body (slides ``object_x``, ``object_y``, hinge ``object_th`` about its centre)
    carries one pad child body per contact (at the model's contact site: by default the two end
    faces, ``object.contacts`` for three or more arms) on a slide joint along the inward
    contact normal with
    ``stiffness = K_stiff`` and ``damping = D_stiff`` (so the slide coordinate is the
    penetration ``delta``), and a ``<connect>`` pins each tip site to its pad site. The pads
    have mass ``pad_mass``; the Rust model carries the same mass as a point at each tip, which
    makes the two the same mechanics. Solver settings are the measured ones: RK4 at 1 ms,
    connect ``solref="0.002 1"``, ``solimp="0.9999 0.9999 0.001 0.5 2"``.

``contact`` (realism check)
    Sphere fingertips against the box faces, MuJoCo's own frictional soft contact (elliptic
    cone), with the normal stiffness calibrated to ``K_stiff`` by :func:`calibrated_solref`
    (flat ``solimp`` ``d`` = :data:`CONTACT_D` and ``solref = (-K (1-d) A, -D (1-d) A)``, ``A``
    read from ``efc_R d / (1-d)``). The pad mass rides at each tip as a welded point body, as
    in the Rust model. Two arms only. The sphere rolls on the face when the last link turns, so
    the contact point moves on the fingertip: one of the ways real contact strays from the ideal
    model.

Names other code relies on: joints ``arm{i}_j{k}``, motors ``arm{i}_m{k}``, tip sites
``arm{i}_tip`` (i = 1, 2, ...; k = 1..n), body ``object`` with joints ``object_x``, ``object_y``,
``object_th``; pads ``pad{i}`` with joints ``pad{i}_slide`` and sites ``pad{i}_site``; connects
``grip{i}``, force sensors ``pad{i}_force`` on the pad sites; the keyframe ``grasp`` holds the
model's initial grasp. The XML's ``timestep`` is the control period of the paper scenarios; the
harness sets ``opt.timestep = dt / substeps`` when it runs a scenario.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import mujoco

    from dualarm._core import Arm, Model


import math
from xml.sax.saxutils import quoteattr

from dualarm.errors import ModelError

VARIANTS = ("pads", "contact")

#: Connect settings measured to reach ~1e-7 m against a converged reference (README, "The gate").
CONNECT_SOLREF = "0.002 1"
CONNECT_SOLIMP = "0.9999 0.9999 0.001 0.5 2"
#: Weld time constant of the rigid grasp's pads, s: the weld carries the shear force and the
#: bending moment, and at the connects' 2 ms its softness put the Rust-MuJoCo difference of a
#: sheared, bent grasp above the gate's ceilings (V_I 0.29 N, object angle 2.4e-4 rad; the
#: difference falls 4x per 4x stiffer weld: it is the weld's). 0.25 ms is MuJoCo's limit at the
#: reference's 8 substeps per 1 ms (twice the physics timestep).
WELD_SOLREF = "0.00025 1"
#: Rotational inertia given to each pad / tip point body, kg m^2 (negligible: 1e-10 vs I_o 7e-3).
POINT_INERTIA = 1e-10
#: Fingertip sphere radius of the contact variant, m.
FINGER_RADIUS = 0.01
#: Flat impedance of the calibrated contact (solimp d). A small d makes MuJoCo's soft contact
#: behave as the calibrated spring also dynamically (the force is ``K (1-d) delta`` plus ``d``
#: times the rigid-contact force); with d = 0.99 it is nearly rigid and the force loops of both
#: controllers bounce the fingers off the box (measured: separation within 10 ms).
CONTACT_D = 0.01
#: impratio of the contact variant (friction rows R = normal R / impratio).
IMPRATIO = 100.0
#: solreffriction of the contact pairs. ``0.002 1`` (2 x dt) let the friction rows saturate
#: the cone at the first step and the grasp slipped (measured with mujoco 4.0.1); 20 ms holds.
FRICTION_SOLREF = "0.02 1"
#: Tangential friction coefficient of the contact variant.
FRICTION = 1.0
#: A contact pair's direct ``solref`` ``(-stiffness, -damping)`` (N/m and N s/m, scaled: see
#: :func:`calibrated_solref`).
Solref = tuple[float, float]
#: The fingertips' direct ``solref`` the contact variant is compiled with once, to read the
#: constraint inertia the calibrated one is computed from (:func:`calibrated_solref`).
PLACEHOLDER_SOLREF = (-1000.0, -1.0)


def _comment(text: str) -> str:
    """``text`` safe inside an XML comment (no ``--``, no trailing ``-``, printable)."""
    safe = "".join(c if c.isprintable() else "?" for c in text).replace("--", "- -")
    return safe + " " if safe.endswith("-") else safe


def _f(x: float) -> str:
    """Format a float at full (round-trip) precision."""
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _quat_z(angle: float) -> str:
    return _vec(math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


def _arm_xml(arm: Arm, i: int, variant: str, pad_mass: float, indent: str) -> list[str]:
    """Nested bodies of arm ``i`` (1-based) in the world frame."""
    lines = []
    n = arm.n
    depth = indent
    for k in range(n):
        length = arm.lengths[k]
        mass = arm.masses[k]
        izz = arm.inertias[k]
        if k == 0:
            pos = _vec(arm.base[0], arm.base[1], 0.0)
            lines.append(
                f'{depth}<body name="arm{i}_link{k + 1}" pos="{pos}" '
                f'quat="{_quat_z(arm.base_angle)}">'
            )
        else:
            lines.append(
                f'{depth}<body name="arm{i}_link{k + 1}" '
                f'pos="{_vec(arm.lengths[k - 1], 0.0, 0.0)}">'
            )
        d = depth + "  "
        lines.append(f'{d}<joint name="arm{i}_j{k + 1}" type="hinge" axis="0 0 1"/>')
        lines.append(
            f'{d}<inertial pos="{_vec(length / 2, 0.0, 0.0)}" mass="{_f(mass)}" '
            f'diaginertia="{_vec(izz * 1e-3, izz, izz)}"/>'
        )
        lines.append(
            f'{d}<geom name="arm{i}_link{k + 1}_geom" type="capsule" '
            f'fromto="0 0 0 {_f(length)} 0 0" size="0.012" contype="0" '
            f'conaffinity="0" rgba="{"0.2 0.4 0.8 1" if i == 1 else "0.8 0.4 0.2 1"}"/>'
        )
        if k == n - 1:
            lines.append(
                f'{d}<site name="arm{i}_tip" pos="{_vec(length, 0.0, 0.0)}" size="0.005"/>'
            )
            if variant == "contact":
                r = FINGER_RADIUS
                lines.append(f'{d}<body name="arm{i}_pad" pos="{_vec(length, 0.0, 0.0)}">')
                lines.append(
                    f'{d}  <inertial pos="0 0 0" mass="{_f(pad_mass)}" '
                    f'diaginertia="{_vec(POINT_INERTIA, POINT_INERTIA, POINT_INERTIA)}"/>'
                )
                lines.append(
                    f'{d}  <geom name="arm{i}_finger" type="sphere" size="{_f(r)}" '
                    f'pos="{_vec(-r, 0.0, 0.0)}" contype="0" conaffinity="0" '
                    'rgba="0.9 0.9 0.2 1"/>'
                )
                lines.append(f"{d}</body>")
        depth = d
    for k in reversed(range(n)):
        depth = indent + "  " * k
        lines.append(f"{depth}</body>")
    return lines


def build(model: Model, variant: str = "pads") -> str:
    """MJCF text of ``model`` (a :class:`dualarm.Model`) for ``variant`` ("pads" | "contact"),
    every number at full (round-trip) precision; for ``contact`` with the fingertips' ``solref``
    calibrated (:func:`compile_model`). Raises :class:`ModelError` for a variant that the model
    cannot express (pads need ``pad_mass > 0``)."""
    if variant == "contact":
        return compile_model(model, variant)[1]
    return _text(model, variant)


def contact_variant_applies(model: Model) -> bool:
    """Whether ``model`` has a ``contact`` variant: point contacts of two arms (the fingers
    touch the box's end faces; a rigid grasp and three or more arms have the pads only)."""
    return not model.object.rigid and len(model.arms) == 2


def compile_model(model: Model, variant: str = "pads") -> tuple[mujoco.MjModel, str]:
    """The compiled MuJoCo model of ``model`` for ``variant`` and its MJCF text (:func:`build`).

    The generated text is parsed once into a ``mujoco.MjSpec``. ``pads`` compiles it once.
    ``contact`` compiles it with a placeholder fingertip ``solref``, reads the normal rows'
    constraint inertia at the keyframe ``grasp`` (:func:`calibrated_solref`), sets the
    calibrated ``solref`` on the spec's two pairs and compiles the spec again; the text
    returned is written with the same two numbers and compiles to the same model (tested).

    The text is written here and not by ``MjSpec.to_xml``: MuJoCo 4.0.1 writes 6 significant
    digits (``1/3`` as ``0.333333``), and an exported file would then compile to parameters
    up to 5e-7 relative away from the model file's."""
    import mujoco

    from dualarm.workers import interruptible  # holds MuJoCo's compile lock

    contact = variant == "contact"
    text = _text(model, variant, (PLACEHOLDER_SOLREF, PLACEHOLDER_SOLREF) if contact else None)
    spec = mujoco.MjSpec.from_string(text)
    m = interruptible(spec.compile)
    if contact:
        refs = calibrated_solref(model, m)
        for i, ref in enumerate(refs, start=1):
            spec.pair(f"touch{i}").solref = ref
        m = interruptible(spec.compile)
        text = _text(model, variant, refs)
    return m, text


def _text(model: Model, variant: str, solref: tuple[Solref, Solref] | None = None) -> str:
    """The generator behind :func:`build`; ``contact`` writes the two given pair ``solref``."""
    if variant not in VARIANTS:
        raise ModelError(f"unknown MJCF variant {variant!r}; expected one of {VARIANTS}")
    c = model.contact
    obj = model.object
    rigid = obj.rigid
    if rigid and variant != "pads":
        raise ModelError(
            f"{model.file}: object.grasp = 'rigid': the {variant} variant builds point "
            "contacts only (the rigid grasp has the pads variant)"
        )
    if c["pad_mass"] <= 0.0:
        raise ModelError(
            f"{model.file}: contact.pad_mass = {c['pad_mass']}: the MuJoCo model "
            "needs pad_mass > 0 (a massless moving body is not allowed)"
        )
    if variant == "contact" and len(model.arms) != 2:
        raise ModelError(
            f"{model.file}: {len(model.arms)} arms: the contact variant puts two fingers on the "
            "box's end faces (three or more arms have the pads variant)"
        )
    if variant == "contact" and abs(obj.size[0] / 2 - obj.half_length) > 1e-12:
        raise ModelError(
            f"{model.file}: object.size[0] = {obj.size[0]}: the contact variant puts the fingers "
            f"on the box faces, so size[0] / 2 must equal half_length = {obj.half_length}"
        )
    *qs, phi = model.initial_grasp()
    delta0 = model.grasp["delta_0"]
    w, h = obj.size
    nh = len(model.arms)
    lines = [
        f"<mujoco model={quoteattr(f'dualarm_{model.name}_{variant}')}>",
        f"  <!-- Generated by dualarm.reference.mjcf from {_comment(model.name)} ({variant}); "
        "do not edit. -->",
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"'
        + (' impratio="10" cone="elliptic"' if variant == "contact" else "")
        + "/>",
        '  <visual><global offwidth="1280" offheight="960"/></visual>',
        "  <worldbody>",
        '    <light pos="0 0.3 2" dir="0 0 -1"/>',
    ]
    for i, arm in enumerate(model.arms, start=1):
        lines += _arm_xml(arm, i, variant, c["pad_mass"], "    ")
    lines.append('    <body name="object" pos="0 0 0">')
    lines.append('      <joint name="object_x" type="slide" axis="1 0 0"/>')
    lines.append('      <joint name="object_y" type="slide" axis="0 1 0"/>')
    lines.append('      <joint name="object_th" type="hinge" axis="0 0 1"/>')
    lines.append(
        f'      <inertial pos="0 0 0" mass="{_f(obj.mass)}" '
        f'diaginertia="{_vec(obj.inertia, obj.inertia, obj.inertia)}"/>'
    )
    if variant == "pads":
        lines.append(
            f'      <geom name="object_geom" type="box" size="{_vec(w / 2, h / 2, 0.02)}" '
            'contype="0" conaffinity="0" rgba="0.3 0.7 0.3 0.6"/>'
        )
        rho0 = [model.grasp["tail_angles"][i][-1] - phi[2] for i in range(nh)]
        for i, (at, nu) in enumerate(obj.sites, start=1):
            lines.append(f'      <body name="pad{i}" pos="{_vec(at[0], at[1], 0.0)}">')
            lines.append(
                f'        <joint name="pad{i}_slide" type="slide" '
                f'axis="{_vec(nu[0], nu[1], 0.0)}" stiffness="{_f(c["K_stiff"])}" '
                f'damping="{_f(c["D_stiff"])}" springref="0"/>'
            )
            if rigid:
                # shear along the tangent S nu, rotation about z: the rigid grasp's springs
                # (+ 0.0: the default sites' -0.0 written as 0.0)
                lines.append(
                    f'        <joint name="pad{i}_shear" type="slide" '
                    f'axis="{_vec(-nu[1] + 0.0, nu[0], 0.0)}" stiffness="{_f(c["K_shear"])}" '
                    f'damping="{_f(c["D_shear"])}" springref="0"/>'
                )
                lines.append(
                    f'        <joint name="pad{i}_rot" type="hinge" axis="0 0 1" '
                    f'stiffness="{_f(c["K_rot"])}" damping="{_f(c["D_rot"])}" springref="0"/>'
                )
            # rigid: the pad's inertia (a cube's: equal about every axis; only z acts)
            izz = max(c["pad_inertia"], POINT_INERTIA) if rigid else POINT_INERTIA
            lines.append(
                f'        <inertial pos="0 0 0" mass="{_f(c["pad_mass"])}" '
                f'diaginertia="{_vec(izz, izz, izz)}"/>'
            )
            # rigid: the site turned by the hand's grasp angle, so that it coincides with the
            # tip site at the grasp (the weld keeps the two frames together)
            quat = f' quat="{_quat_z(rho0[i - 1])}"' if rigid else ""
            lines.append(f'        <site name="pad{i}_site" pos="0 0 0"{quat} size="0.004"/>')
            lines.append("      </body>")
    else:
        lines.append(
            f'      <geom name="object_geom" type="box" size="{_vec(w / 2, h / 2, 0.02)}" '
            'contype="0" conaffinity="0" rgba="0.3 0.7 0.3 0.6"/>'
        )
    lines.append("    </body>")
    lines.append("  </worldbody>")
    if variant == "contact":
        assert solref is not None  # compile_model passes the placeholder or the calibrated
        lines.append("  <contact>")
        for i in (1, 2):
            lines.append(
                f'    <pair name="touch{i}" geom1="arm{i}_finger" geom2="object_geom" '
                f'condim="3" friction="{_vec(FRICTION, FRICTION, 0.005, 1e-4, 1e-4)}" '
                f'solref="{_vec(*solref[i - 1])}" solreffriction="{FRICTION_SOLREF}" '
                f'solimp="{_vec(CONTACT_D, CONTACT_D, 0.001, 0.5, 2)}"/>'
            )
        lines.append("  </contact>")
    if variant == "pads":
        lines.append("  <equality>")
        for i in range(1, nh + 1):
            kind, ref = ("weld", WELD_SOLREF) if rigid else ("connect", CONNECT_SOLREF)
            lines.append(
                f'    <{kind} name="grip{i}" site1="arm{i}_tip" site2="pad{i}_site" '
                f'solref="{ref}" solimp="{CONNECT_SOLIMP}"/>'
            )
        lines.append("  </equality>")
    if variant == "pads":
        # Force sensors on the pads: the force between pad and object (MuJoCo's own
        # ``mj_rnePostConstraint`` quantities), in the pad frame; see mujoco_plant.
        lines.append("  <sensor>")
        for i in range(1, nh + 1):
            lines.append(f'    <force name="pad{i}_force" site="pad{i}_site"/>')
            if rigid:
                lines.append(f'    <torque name="pad{i}_torque" site="pad{i}_site"/>')
        lines.append("  </sensor>")
    lines.append("  <actuator>")
    for i, arm in enumerate(model.arms, start=1):
        for k in range(1, arm.n + 1):
            lines.append(f'    <motor name="arm{i}_m{k}" joint="arm{i}_j{k}" gear="1"/>')
    lines.append("  </actuator>")
    qpos = [x for q in qs for x in q] + list(phi)
    if variant == "pads":
        qpos += ([delta0, 0.0, 0.0] if rigid else [delta0]) * nh
    lines.append("  <keyframe>")
    lines.append(f'    <key name="grasp" qpos="{_vec(*qpos)}"/>')
    lines.append("  </keyframe>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def calibrated_solref(model: Model, m: mujoco.MjModel) -> tuple[Solref, Solref]:
    """The two fingertips' calibrated contact ``solref`` ``(-k', -b')`` from the contact
    variant ``m`` compiled with any direct ``solref`` (:func:`compile_model`).

    MuJoCo's soft contact with flat impedance ``d`` and direct (negative) ``solref = (-k', -b')``
    settles at the normal force ``k' delta / ((1 - d) A)``, ``A`` the diagonal of the constraint
    inertia of the normal row. Writing ``k' = K (1 - d) A`` and ``b' = D (1 - d) A``, with
    ``A = efc_R d / (1 - d)`` read at the keyframe ``grasp`` after ``mj_forward``, makes the
    static normal force ``K delta`` (N/m, N s/m: ``K_stiff``, ``D_stiff``; README, "The gate").
    Dynamically the contact still differs from an ideal spring; the contact variant is compared
    with looser budgets for that reason.
    """
    import mujoco

    from dualarm.reference.elements import Elements

    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    c = model.contact
    refs = []
    fingers = Elements.of(m, model, "contact", "generated MJCF (contact)").fingers
    for i, gid in enumerate(fingers, start=1):
        rows = [j for j in range(d.ncon) if gid in (d.contact[j].geom1, d.contact[j].geom2)]
        if not rows:
            raise ModelError(
                f"{model.file}: contact variant: fingertip {i} does not touch the "
                "object at the initial grasp"
            )
        adr = d.contact[rows[0]].efc_address
        imp = float(d.efc_KBIP[adr][2])
        area = float(d.efc_R[adr]) * imp / (1.0 - imp)
        refs.append((-c["K_stiff"] * (1.0 - imp) * area, -c["D_stiff"] * (1.0 - imp) * area))
    return refs[0], refs[1]
