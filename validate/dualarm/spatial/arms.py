"""Real robot arms: a spatial serial chain read from any model MuJoCo compiles (MJCF or URDF).

``load_arm(FILE, hand=NAME)`` compiles the file with MuJoCo and reads the *parameters* of the
chain from the compiled model (``mjModel``: body offsets and orientations, inertial frames,
masses, principal inertias, joint types, axes and anchors, armature, damping, stiffness and
spring reference, ``qpos0``, gravity, the hand site or body). The dynamics are then the Rust
core's own (``dualarm_core::spatial``: FK, Jacobian, ``J_dot q_dot``, CRBA mass matrix, RNEA
bias with gravity, passive forces), never MuJoCo's: MuJoCo's functions are only the reference
the tests and ``check-arm`` compare with.

The chain is the path from the world to the hand: every joint on it is an arm joint, in the
file's order. Bodies below the chain's root that hang off the path (fingers, a camera mount)
are carried as rigid bodies; their own joints are held at ``qpos0``. What the core cannot
represent is a :class:`~dualarm.errors.ModelError` naming the element, never a silent
approximation:

- a ball or free joint on the chain, or no joint between the world and the hand;
- a tendon that couples an arm joint or pulls on an arm body;
- an equality constraint on an arm joint or body (coupled joints, welds);
- gravity compensation on an arm body (``gravcomp``).

Joint friction loss is not part of the smooth dynamics (it is a constraint in MuJoCo):
the arm reports it (:attr:`Arm3.frictionloss`) and leaves it out.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm._core import SpatialArm

import threading
from pathlib import Path

import numpy as np

from dualarm.errors import ModelError
from dualarm.reference import mujoco_log  # noqa: F401 (warnings kept, no log file)
from dualarm.workers import interruptible


class Arm3:
    """A spatial arm (module doc): the Rust core's ``SpatialArm`` plus what was read to build
    it. ``q`` is in the order of :attr:`joint_names` (the file's joint order); world frame,
    SI units. Methods: ``tip(q)``, ``hand(q)`` (origin and rotation), ``jacobian(q)`` (6 x n:
    linear over angular), ``jacobian_dot_times(q, qd)``, ``mass_matrix(q)``, ``bias(q, qd)``
    (with gravity), ``passive(q, qd)``, ``manipulability(q, rows=3)`` and
    ``manipulability_grad(q, rows=3)``."""

    def __init__(
        self, core: SpatialArm, source: str, hand: str, hand_kind: str, info: dict[str, Any]
    ) -> None:
        self._core = core
        self.source = source
        self.hand_name = hand
        self.hand_kind = hand_kind
        #: Joint names, qpos and dof addresses in the compiled model, limits, friction loss.
        self.info = info

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._core.n

    @property
    def joint_names(self) -> list[str]:
        """The chain's joints, base to hand (the order of ``q``)."""
        return self._core.joint_names

    @property
    def frictionloss(self) -> np.ndarray:
        """Each joint's friction loss (N m or N): not part of the smooth dynamics."""
        return np.asarray(self.info["frictionloss"])

    @property
    def limits(self) -> np.ndarray:
        """Joint ranges ``(n, 2)`` (rad or m); ``[-pi, pi]`` where the file sets none."""
        return np.asarray(self.info["range"])

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._core, name)

    def __repr__(self) -> str:
        return f"Arm3({self.source!r}, hand={self.hand_name!r}, n={self.n})"


def quat_matrix(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """The rotation matrix (3 x 3) of a quaternion ``(w, x, y, z)``, normalised first."""
    import mujoco

    q = np.asarray(q, float)
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, q / np.linalg.norm(q))
    return r.reshape(3, 3)


def _name(m: mujoco.MjModel, kind: int, i: int) -> str:
    import mujoco

    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


#: The mesh files MuJoCo reads (its mesh asset's formats); a URDF's other meshes (Collada
#: ``.dae``, the common visual format) are left out of a scene's model.
MESH_FORMATS = (".stl", ".obj", ".msh")


def _urdf_root(text: str, source: str | PathLike[str]) -> Any:
    """The parsed ``<robot>`` of a URDF, checked as :func:`urdf_for_dynamics` says."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ModelError(f"{source}: not XML: {e}") from None
    if root.tag != "robot":
        raise ModelError(f"{source}: not a URDF (root element <{root.tag}>, expected <robot>)")
    for link in root.findall("link"):
        geometry = link.findall("visual") + link.findall("collision")
        if geometry and link.find("inertial") is None:
            raise ModelError(
                f"{source}: link {link.get('name')!r} has geometry but no <inertial>: its mass "
                "would come from its meshes, which the arm model does not read"
            )
    return root


def _urdf_text(root: Any) -> str:
    """The URDF ``root`` with dualarm's MuJoCo extension (every fixed link its own body, so a
    hand link keeps its name; the visual geometry kept where it is left in)."""
    import xml.etree.ElementTree as ET

    for old in root.findall("mujoco"):
        root.remove(old)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", fusestatic="false", discardvisual="false")
    return ET.tostring(root, encoding="unicode")


def urdf_for_dynamics(text: str, source: str | PathLike[str]) -> str:
    """A URDF as MuJoCo should compile it for the arm's dynamics: every fixed link kept as its
    own body (``fusestatic="false"``, so a hand link keeps its name) and the visual and
    collision geometry left out (geometry does not enter the dynamics: every link must then
    carry its own ``<inertial>``, else a ModelError names it)."""
    root = _urdf_root(text, source)
    for link in root.findall("link"):
        for g in link.findall("visual") + link.findall("collision"):
            link.remove(g)
    return _urdf_text(root)


def package_roots(search: Sequence[Path] = ()) -> list[Path]:
    """Where a URDF's ``package://NAME/...`` is looked for, in order: each folder of
    ``ROS_PACKAGE_PATH`` (as ROS users set it), then ``search`` (a scene's own folder)."""
    import os

    env = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return [*env, *search]


def resolve_mesh(name: str, urdf: Path, roots: Sequence[Path]) -> Path | None:
    """The file a URDF's mesh ``filename`` names, or None where it is not found:
    ``package://NAME/rest`` as ``ROOT/NAME/rest`` for the first root of ``roots`` that has it
    (a root may also be the package's folder itself, or hold it one level down beside its
    ``package.xml``, as a workspace's ``src`` does), ``file://`` and absolute paths as they
    are, a relative path from the URDF's folder."""
    if name.startswith("package://"):
        pkg, _, rest = name[len("package://") :].partition("/")
        for root in roots:
            dirs = [root / pkg, *([root] if root.name == pkg else [])]
            dirs += [d.parent for d in sorted(root.glob(f"*/{pkg}/package.xml"))]
            for d in dirs:
                if (d / rest).is_file():
                    return d / rest
        return None
    p = Path(name[len("file://") :] if name.startswith("file://") else name)
    f = p if p.is_absolute() else urdf.parent / p
    return f if f.is_file() else None


def urdf_for_scene(
    text: str, source: Path, search: Sequence[Path] = ()
) -> tuple[str, list[tuple[str, str]]]:
    """A URDF as a scene's MuJoCo model attaches it (the report's frames draw it): the bodies
    of :func:`urdf_for_dynamics`, with each link's visual and collision meshes where MuJoCo
    can read them (:func:`resolve_mesh` over :func:`package_roots`, as absolute paths; a
    format of :data:`MESH_FORMATS`), the others left out: ``(xml, [(mesh, why left out)])``. The
    dynamics are the links' ``<inertial>`` either way (the geometry carries no mass)."""
    from dualarm.inputs import regular_if_present

    root = _urdf_root(text, source)
    roots = package_roots(search)
    left: list[tuple[str, str]] = []
    for link in root.findall("link"):
        for g in link.findall("visual") + link.findall("collision"):
            mesh = g.find("geometry/mesh")
            if mesh is None:  # a box, cylinder or sphere: nothing to find
                continue
            name = mesh.get("filename", "")
            f = resolve_mesh(name, source, roots)
            if f is None or f.suffix.lower() not in MESH_FORMATS:
                left.append((name, "not found" if f is None else f"{f.suffix} not read"))
                link.remove(g)
                continue
            regular_if_present(f, f"mesh file of {source}")  # a FIFO never opened
            mesh.set("filename", str(f.resolve()))
    return _urdf_text(root), left


def arm_spec(
    path: Path, search: Sequence[Path] = ()
) -> tuple[mujoco.MjSpec, list[tuple[str, str]]]:
    """The ``mujoco.MjSpec`` of an arm file as a scene's MuJoCo model attaches it, and the
    meshes it leaves out: an MJCF as written; a URDF through :func:`urdf_for_scene` (its
    ``package://`` meshes found from ``search`` too)."""
    import mujoco

    from dualarm.inputs import read_text

    if path.suffix.lower() != ".urdf":
        return interruptible(lambda: mujoco.MjSpec.from_file(str(path))), []
    xml, left = urdf_for_scene(read_text(path, "URDF file"), path, search)
    return interruptible(lambda: mujoco.MjSpec.from_string(xml)), left


def _check_references(path: Path, text: str, depth: int = 0) -> list[Path]:
    """Every file an MJCF names (``<include file>``, and the ``file`` of a mesh, texture,
    height field, skin or model, looked for beside ``path`` and in the ``<compiler>``'s
    ``meshdir``, ``texturedir`` and ``assetdir``) refused by name if it is a folder, a FIFO or
    a device, before MuJoCo opens it (a FIFO blocked its compile for good); an include is read
    through the input reader (size cap) and scanned the same way. Text that is not XML is left
    to MuJoCo's own message. The files found (what the compiled model depends on)."""
    import xml.etree.ElementTree as ET

    from dualarm.inputs import read_text, regular_if_present

    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return []
    found: list[Path] = []
    base = path.parent
    dirs = [base]
    for c in root.iter("compiler"):
        dirs += [base / c.get(k, "") for k in ("assetdir", "meshdir", "texturedir") if c.get(k)]
    for e in root.iter():
        name = e.get("file")
        if not name:
            continue
        if e.tag == "include":
            f = base / name
            regular_if_present(f, f"MJCF file included by {path}")
            if f.is_file() and depth < 20:
                text_f = read_text(f, f"MJCF file included by {path}")
                found += [f, *_check_references(f, text_f, depth + 1)]
            continue
        for d in dirs:
            regular_if_present(d / name, f"{e.tag} file of {path}")
            found += [d / name] if (d / name).is_file() else []
    return found


def compile_file(
    path: str | PathLike[str], what: str = "MJCF or URDF file"
) -> tuple[mujoco.MjModel, str]:
    """``(mujoco.MjModel, text)`` of an MJCF or URDF file, read once through the input reader
    (size cap, UTF-8) and compiled by MuJoCo (a ``.urdf`` through :func:`urdf_for_dynamics`);
    a ModelError naming the file when it is missing or MuJoCo refuses it. The one compiler of
    users' model files: ``--mjcf`` (:func:`dualarm.reference.mujoco_plant.load_mjcf`) and the
    arms. The caller gets its own copy of the model (:func:`shared_model`)."""
    import copy

    m, text = _compiled(path, what)
    return copy.copy(m), text


def shared_model(path: str | PathLike[str]) -> mujoco.MjModel:
    """The compiled model of :func:`compile_file`, shared with every caller that reads it (not
    to be changed): a file compiled before in this process, with its text and every file it
    names unchanged (path, modification time), is not compiled again (a 3-D command read each
    arm file about twenty times, 44 ms a Panda; a copy costs 16 ms)."""
    return _compiled(path, "MJCF or URDF file")[0]


def _compiled(path: str | PathLike[str], what: str) -> tuple[mujoco.MjModel, str]:
    import mujoco

    from dualarm.inputs import read_text

    p = Path(path)
    if not p.exists():
        raise ModelError(f"{p}: no such {what}")
    # the size cap and UTF-8, named, before MuJoCo reads it; a folder, FIFO or device is
    # refused by name, never opened to read
    text = read_text(p, what)
    urdf = p.suffix.lower() == ".urdf"
    refs = [] if urdf else _check_references(p, text)  # a URDF's meshes are left out
    key = (str(p.resolve()), text, tuple((str(f), f.stat().st_mtime_ns) for f in refs))
    m = _COMPILED.get(key)
    if m is None:
        try:
            if urdf:
                xml = urdf_for_dynamics(text, p)
                m = interruptible(lambda: mujoco.MjModel.from_xml_string(xml))
            else:
                m = interruptible(lambda: mujoco.MjModel.from_xml_path(str(p)))
        except ValueError as e:
            why = "; ".join(line.strip() for line in str(e).strip().splitlines() if line.strip())
            raise ModelError(f"{p}: MuJoCo cannot compile it: {why}") from None
        with _COMPILED_LOCK:  # the levels' runs compile in threads
            while len(_COMPILED) >= 32:  # oldest first
                del _COMPILED[next(iter(_COMPILED))]
            _COMPILED[key] = m
    return m, text


_COMPILED: dict[tuple[Any, ...], mujoco.MjModel] = {}
_COMPILED_LOCK = threading.Lock()


def compile_model(path: str | PathLike[str]) -> mujoco.MjModel:
    """The compiled ``mujoco.MjModel`` of an MJCF or URDF file (:func:`compile_file`)."""
    return compile_file(path)[0]


def read_arm(
    m: mujoco.MjModel,
    hand: str,
    source: str,
    base_pos: Sequence[float] | np.ndarray | None = None,
    base_quat: Sequence[float] | np.ndarray | None = None,
) -> Arm3:
    """The arm of compiled model ``m`` whose hand is the site or body ``hand`` (module doc)."""
    params, hand_kind, info = arm_params(m, hand, source, base_pos, base_quat)
    return build(params, hand, hand_kind, info)


def build(params: dict[str, Any], hand: str, hand_kind: str, info: dict[str, Any]) -> Arm3:
    """The :class:`Arm3` of the core's ``SpatialArm`` parameters ``params`` (keyword
    arguments, as :func:`arm_params` gives them; a perturbed copy for the suspects)."""
    from dualarm import _core

    return Arm3(_core.SpatialArm(**params), params["source"], hand, hand_kind, info)


def arm_params(
    m: mujoco.MjModel,
    hand: str,
    source: str,
    base_pos: Sequence[float] | np.ndarray | None = None,
    base_quat: Sequence[float] | np.ndarray | None = None,
) -> tuple[dict[str, Any], str, dict[str, Any]]:
    """The parameters of the arm of ``m`` (module doc): the core's ``SpatialArm`` keyword
    arguments, the hand's kind (``site`` or ``body``) and what was read (addresses, ranges,
    friction loss, the bodies and the locked joints)."""
    import mujoco

    obj = mujoco.mjtObj
    site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, hand)
    if site >= 0:
        hand_body, hand_kind = int(m.site_bodyid[site]), "site"
        hand_pos, hand_quat = m.site_pos[site], m.site_quat[site]
    else:
        hand_body = mujoco.mj_name2id(m, obj.mjOBJ_BODY, hand)
        if hand_body < 0:
            raise ModelError(f"{source}: hand {hand!r}: no site or body of that name")
        hand_kind = "body"
        hand_pos, hand_quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    path = [hand_body]
    while m.body_parentid[path[-1]] != 0:
        path.append(int(m.body_parentid[path[-1]]))
    path.reverse()  # from the chain's root (a child of the world) to the hand's body
    if hand_body == 0:
        raise ModelError(f"{source}: hand {hand!r} is on the world body: no joint moves it")
    root = path[0]
    subtree = [b for b in range(1, m.nbody) if _ancestor(m, root, b)]
    index = {b: i for i, b in enumerate(subtree)}
    on_path = set(path)
    jtype = mujoco.mjtJoint
    joints = []
    for b in path:
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            kind = int(m.jnt_type[j])  # the enum does not compare with numpy integers
            if kind not in (int(jtype.mjJNT_HINGE), int(jtype.mjJNT_SLIDE)):
                what = "ball" if kind == int(jtype.mjJNT_BALL) else "free"
                raise ModelError(
                    f"{source}: joint {_name(m, obj.mjOBJ_JOINT, j)!r} on the chain to "
                    f"{hand!r} is a {what} joint: the spatial arm takes hinge and slide joints"
                )
            joints.append(j)
    if not joints:
        raise ModelError(f"{source}: no joint between the world and the hand {hand!r}")
    arm_joints = set(joints)
    arm_bodies = set(subtree)
    _refuse_couplings(m, source, arm_joints, arm_bodies)
    for b in subtree:
        if m.body_gravcomp[b] != 0:
            raise ModelError(
                f"{source}: body {_name(m, obj.mjOBJ_BODY, b)!r} has gravcomp = "
                f"{m.body_gravcomp[b]:g}: gravity compensation is not part of the arm model"
            )
    names = [_name(m, obj.mjOBJ_JOINT, j) for j in joints]
    dof = [int(m.jnt_dofadr[j]) for j in joints]
    qadr = [int(m.jnt_qposadr[j]) for j in joints]
    rng = [
        list(m.jnt_range[j]) if m.jnt_limited[j] else [-np.pi, np.pi] for j in joints
    ]  # fmt: skip
    parent = [index.get(int(m.body_parentid[b]), -1) for b in subtree]
    params = dict(
        source=source,
        body_names=[_name(m, obj.mjOBJ_BODY, b) for b in subtree],
        body_parent=parent,
        body_pos=m.body_pos[subtree].tolist(),
        body_quat=m.body_quat[subtree].tolist(),
        body_mass=m.body_mass[subtree].tolist(),
        body_ipos=m.body_ipos[subtree].tolist(),
        body_iquat=m.body_iquat[subtree].tolist(),
        body_inertia=m.body_inertia[subtree].tolist(),
        joint_names=names,
        joint_kind=[
            "hinge" if int(m.jnt_type[j]) == int(jtype.mjJNT_HINGE) else "slide" for j in joints
        ],
        joint_body=[index[int(m.jnt_bodyid[j])] for j in joints],
        joint_axis=m.jnt_axis[joints].tolist(),
        joint_anchor=m.jnt_pos[joints].tolist(),
        joint_q0=[float(m.qpos0[a]) for a in qadr],
        joint_armature=[float(m.dof_armature[d]) for d in dof],
        joint_damping=[float(m.dof_damping[d]) for d in dof],
        joint_stiffness=[float(m.jnt_stiffness[j]) for j in joints],
        joint_springref=[float(m.qpos_spring[a]) for a in qadr],
        hand_body=index[hand_body],
        hand_pos=list(map(float, hand_pos)),
        hand_quat=list(map(float, hand_quat)),
        gravity=list(map(float, m.opt.gravity)),
        base_pos=list(map(float, base_pos if base_pos is not None else (0.0, 0.0, 0.0))),
        base_quat=list(map(float, base_quat if base_quat is not None else (1.0, 0, 0, 0))),
    )
    info = {
        "joints": joints,
        "dof": dof,
        "qpos": qadr,
        "range": rng,
        "frictionloss": [float(m.dof_frictionloss[d]) for d in dof],
        "bodies": subtree,
        "path": path,
        "locked_joints": [
            _name(m, obj.mjOBJ_JOINT, j)
            for b in subtree
            if b not in on_path
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
        ],
    }
    return params, hand_kind, info


def _ancestor(m: mujoco.MjModel, a: int, b: int) -> bool:
    while b > 0:
        if b == a:
            return True
        b = int(m.body_parentid[b])
    return False


def _refuse_couplings(
    m: mujoco.MjModel, source: str | PathLike[str], arm_joints: set[Any], arm_bodies: set[Any]
) -> None:
    import mujoco

    obj, wrap, eq = mujoco.mjtObj, mujoco.mjtWrap, mujoco.mjtEq
    for t in range(m.ntendon):
        for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
            kind, oid = int(m.wrap_type[w]), int(m.wrap_objid[w])
            hits = (kind == int(wrap.mjWRAP_JOINT) and oid in arm_joints) or (
                kind == int(wrap.mjWRAP_SITE) and int(m.site_bodyid[oid]) in arm_bodies
            )
            if hits:
                raise ModelError(
                    f"{source}: tendon {_name(m, obj.mjOBJ_TENDON, t)!r} acts on the arm: "
                    "tendons are not part of the arm model"
                )
    for e in range(m.neq):
        kind, o1, o2 = int(m.eq_type[e]), int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        body_pair = int(m.eq_objtype[e]) == int(obj.mjOBJ_BODY)
        if kind == int(eq.mjEQ_JOINT):
            hit = o1 in arm_joints or o2 in arm_joints
        elif kind in (int(eq.mjEQ_CONNECT), int(eq.mjEQ_WELD)) and body_pair:
            hit = o1 in arm_bodies or o2 in arm_bodies
        else:
            hit = False
        if hit:
            raise ModelError(
                f"{source}: equality {_name(m, obj.mjOBJ_EQUALITY, e)!r} constrains the arm "
                "(coupled joints or a weld): not part of the arm model"
            )


def load_arm(
    path: str | PathLike[str],
    hand: str,
    base_pos: Sequence[float] | np.ndarray | None = None,
    base_quat: Sequence[float] | np.ndarray | None = None,
) -> Arm3:
    """The spatial arm of an MJCF or URDF file whose hand is the site or body ``hand``,
    optionally placed at ``base_pos`` (m) and ``base_quat`` (w, x, y, z) in the world (module
    doc; a :class:`~dualarm.errors.ModelError` names what cannot be represented)."""
    return read_arm(shared_model(path), hand, str(path), base_pos, base_quat)


def random_states(arm: Arm3, count: int, seed: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``count`` random states: ``q`` uniform within the joint ranges, ``q_dot`` normal (2
    per s)."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.limits.T
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.normal(scale=2.0, size=arm.n)
