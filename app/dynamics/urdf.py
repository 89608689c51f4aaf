"""Serial arms from URDF robot descriptions: a URDF becomes the parameters of a :class:`SerialChain`.

A URDF places each joint by a full rigid transform (``<origin xyz rpy>``) and any axis; the chain is
described by Craig's modified Denavit-Hartenberg parameters (ch. 3, eq. 3.6). Both describe the same
lines in space, so the conversion is exact:

1. The description is read by yourdfpy (a maintained URDF parser) from a hardened XML parse: no DTD,
   no entities, no network, no files; meshes are never loaded.
2. The tree must be a serial chain: one root, revolute, continuous, prismatic or fixed joints only
   (no floating, planar or mimic joints), and the moving joints all on one path. Links hung on fixed
   joints are rigidly part of the body they hang from; their inertias are merged into it.
3. With every joint at zero, each moving joint i is a line in space (a point and the unit axis Z_i,
   the URDF axis, so that q_i keeps the URDF's sign). The DH frames follow Craig's Sec. 3.4 recipe:
   X_i along the common normal from axis i to axis i+1 (through their intersection when they meet,
   and through the previous common normal's foot when they are parallel), a_i its length, alpha_i the
   twist about it, d_i and theta_i the offsets along and about Z_i. Frame n takes X_n = X_{n-1}.
4. Frame 0 is the lab's base frame: +Y0 is the URDF's +z (up; gravity is -9.81 m/s^2 along it, the
   URDF convention), its origin is the point of joint 1's axis nearest the origin of the link that
   carries joint 1 (the arm's base link), and X0
   is horizontal, normal to joint 1's axis (the URDF's x when joint 1 is vertical), so a_0 = 0.
5. Each body's mass, centre of mass and inertia (URDF ``<inertial>``, about its own origin and axes)
   are expressed in its DH frame; ``<dynamics damping friction>`` become viscous and Coulomb friction.
6. Box, cylinder and sphere ``<visual>``s become the chain's ``visuals``, placed in their body's DH
   frame (the base's in frame 0), with their colours, for the 3-D view; meshes are counted in a note
   (a URDF upload carries no mesh files).

The joint-space dynamics (M, V, G of eq. 10.12) do not depend on where the frames sit, so the chain
has exactly the URDF arm's dynamics; only Cartesian positions are reported in frame 0.
"""

from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from app.arms.base import InputError
from app.dynamics.serial_chain import MAX_LINKS, LinkParams, SerialChainParams, VisualShape

__all__ = ["MAX_URDF_BYTES", "UrdfArm", "chain_from_urdf"]

#: Largest URDF accepted, in bytes (a serial arm's description is a few kilobytes).
MAX_URDF_BYTES = 1_000_000
#: Largest number of links (of any joint type) in a description.
MAX_URDF_LINKS = 500

_MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
_URDF_GRAVITY = 9.81          # URDF's convention: gravity along -z of the root link's frame
_EPS = 1e-9                   # lengths [m] and sines below this count as zero (axes meet, are parallel)


@dataclass
class UrdfArm:
    """A URDF read as a serial chain.

    Attributes
    ----------
    name
        The robot's name in the URDF.
    params
        :class:`SerialChainParams` of the chain. Its task is the one the chain picks by itself, written
        out: the tool point's (x, y, z) in frame 0, or for a planar arm (every axis horizontal and
        parallel: the book's vertical plane, x-y with y up) its (x, y) or (x, y, phi), as for the book's
        arms.
    joint_names
        The URDF names of the moving joints, base to tool (joint i of the chain is ``joint_names[i-1]``).
    link_names
        For each chain link, the URDF links it is made of (the moving joint's child first, then those
        fixed to it).
    base
        Frame 0 in the URDF root link's frame, a 4 x 4 homogeneous transform (a point x of the chain's
        frame 0 is ``base @ [x, 1]`` in the URDF's coordinates).
    limits
        Each moving joint's URDF limits (lower, upper, velocity, effort; None where not given); the
        chain does not enforce them.
    notes
        What the conversion decided that a user should know (the tool point, merged links, what is
        not modelled).
    """

    name: str
    params: SerialChainParams
    joint_names: list[str]
    link_names: list[list[str]]
    base: np.ndarray
    limits: list[dict[str, Optional[float]]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# -- reading -----------------------------------------------------------------------
def _parse(text: str | bytes) -> Any:
    """The URDF's ``Robot`` (yourdfpy's dataclasses), from a parse that reads nothing but the text."""
    from lxml import etree
    import yourdfpy

    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    if len(data) > MAX_URDF_BYTES:
        raise InputError(f"urdf: the description is {len(data)} bytes; at most {MAX_URDF_BYTES} are allowed")
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise InputError("urdf: DOCTYPE and ENTITY declarations are not allowed in a URDF")
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False,
                             remove_blank_text=True)
    try:
        root = etree.fromstring(data, parser=parser)
    except etree.XMLSyntaxError as exc:
        raise InputError(f"urdf: not well-formed XML: {exc}") from None
    if b"${" in data or root.find("{http://www.ros.org/wiki/xacro}macro") is not None \
            or root.find("{http://www.ros.org/wiki/xacro}include") is not None:
        raise InputError("urdf: this is a xacro file (it has ${...} expressions, xacro:macro or xacro:include); "
                         "expand it to plain URDF first: xacro arm.urdf.xacro > arm.urdf")
    if root.tag != "robot":
        raise InputError(f"urdf: the root element must be <robot>, got <{root.tag}>")
    if not root.get("name"):
        raise InputError("urdf: <robot> needs a name attribute")
    try:
        robot = yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, load_meshes=False,
                                   build_collision_scene_graph=False, load_collision_meshes=False).robot
    except InputError:
        raise
    except Exception as exc:  # the parser's own errors (a missing attribute, a number that is not one)
        raise InputError(f"urdf: could not be read: {type(exc).__name__}: {exc}") from None
    return robot


def _finite(value: Any, what: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"urdf: {what} must be numbers, got {value!r}") from None
    if shape is not None and arr.shape != shape:
        raise InputError(f"urdf: {what} must have {int(np.prod(shape))} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"urdf: {what} holds a value that is not finite: {arr.tolist()}")
    return arr


def _origin(T: Any, what: str) -> np.ndarray:
    return np.eye(4) if T is None else _finite(T, f"{what} origin", (4, 4))


# -- the tree ----------------------------------------------------------------------
def _serial_path(robot: Any) -> tuple[str, dict[str, Any], dict[str, list[Any]], list[Any]]:
    """Root link, links by name, child joints by parent link, and the moving joints base to tool."""
    links = {link.name: link for link in robot.links}
    if not links:
        raise InputError("urdf: the robot has no <link>")
    if len(links) > MAX_URDF_LINKS:
        raise InputError(f"urdf: {len(links)} links; at most {MAX_URDF_LINKS} are allowed")
    if len(links) != len(robot.links):
        raise InputError("urdf: two links have the same name")
    children: dict[str, list[Any]] = {name: [] for name in links}
    parent_of: dict[str, str] = {}
    for joint in robot.joints:
        for end in ("parent", "child"):
            if getattr(joint, end) not in links:
                raise InputError(f"urdf: joint {joint.name!r} names {end} link {getattr(joint, end)!r}, "
                                 "which is not a <link> of the robot")
        if joint.child in parent_of:
            raise InputError(f"urdf: link {joint.child!r} is the child of two joints; a URDF must be a tree")
        if joint.type not in (*_MOVING, "fixed"):
            raise InputError(f"urdf: joint {joint.name!r} is {joint.type!r}; a serial arm may have revolute, "
                             "continuous, prismatic and fixed joints only")
        if joint.mimic is not None:
            raise InputError(f"urdf: joint {joint.name!r} mimics {joint.mimic.joint!r}; mimic joints are not "
                             "supported (each moving joint must be driven on its own)")
        parent_of[joint.child] = joint.parent
        children[joint.parent].append(joint)
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        raise InputError(f"urdf: a robot must have exactly one root link, found {len(roots)}"
                         + (f" ({', '.join(roots[:5])})" if roots else " (the joints form a loop)"))

    def moving_below(name: str, seen: set[str]) -> int:
        if name in seen:
            raise InputError("urdf: the joints form a loop")
        seen.add(name)
        return sum((j.type in _MOVING) + moving_below(j.child, seen) for j in children[name])

    path: list[Any] = []
    link = roots[0]
    while True:
        branches = [j for j in children[link] if j.type in _MOVING or moving_below(j.child, set())]
        if len(branches) > 1:
            raise InputError(f"urdf: not a serial chain: link {link!r} carries moving joints on "
                             f"{len(branches)} branches ({', '.join(j.name for j in branches)}); remove the "
                             "extra branches (a gripper's fingers, say) or make their joints fixed")
        if not branches:
            break
        if branches[0].type in _MOVING:
            path.append(branches[0])
        link = branches[0].child
    if not path:
        raise InputError("urdf: the robot has no moving joint (revolute, continuous or prismatic)")
    if len(path) > MAX_LINKS:
        raise InputError(f"urdf: {len(path)} moving joints; a chain may have at most {MAX_LINKS}")
    return roots[0], links, children, path


def _world_frames(root: str, children: dict[str, list[Any]]) -> dict[str, np.ndarray]:
    """Each link's frame in the root's frame, all joints at zero."""
    frames = {root: np.eye(4)}
    stack = [root]
    while stack:
        name = stack.pop()
        for joint in children[name]:
            frames[joint.child] = frames[name] @ _origin(joint.origin, f"joint {joint.name!r}")
            stack.append(joint.child)
    return frames


def _body_links(start: str, children: dict[str, list[Any]]) -> list[str]:
    """``start`` and every link hung below it by fixed joints only (a rigid body)."""
    out, stack = [], [start]
    while stack:
        name = stack.pop()
        out.append(name)
        stack.extend(j.child for j in reversed(children[name]) if j.type == "fixed")
    return out


def _mass_properties(names: list[str], links: dict[str, Any], frames: dict[str, np.ndarray]
                     ) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass, centre of mass and inertia about it (root axes) of the links ``names``."""
    masses, coms, inertias = [], [], []
    for name in names:
        inertial = links[name].inertial
        if inertial is None:
            continue
        m = float(_finite(inertial.mass or 0.0, f"link {name!r} mass"))
        if m < 0:
            raise InputError(f"urdf: link {name!r} has mass {m}; a mass must be >= 0")
        T = frames[name] @ _origin(inertial.origin, f"link {name!r} inertial")
        inertia = _finite(inertial.inertia if inertial.inertia is not None else np.zeros((3, 3)),
                          f"link {name!r} inertia", (3, 3))
        masses.append(m)
        coms.append(T[:3, 3])
        inertias.append(T[:3, :3] @ inertia @ T[:3, :3].T)
    total = float(sum(masses))
    # A massless body may still have rotational inertia (the PUMA's link 1); its centre is then moot.
    com = sum((m * c for m, c in zip(masses, coms)), np.zeros(3)) / total if total > 0 else np.zeros(3)
    inertia = np.zeros((3, 3))
    for m, c, I in zip(masses, coms, inertias):      # parallel axes onto the common centre
        r = c - com
        inertia += I + m * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return total, com, inertia


# -- Denavit-Hartenberg frames (Craig Sec. 3.4) ---------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _angle(a: np.ndarray, b: np.ndarray, about: np.ndarray) -> float:
    """Angle from unit vector a to unit vector b about the unit axis ``about`` (both normal to it)."""
    return math.atan2(float(np.cross(a, b) @ about), float(a @ b))


def _common_normal(foot: np.ndarray, z: np.ndarray, p: np.ndarray, z_next: np.ndarray,
                   x_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Origin O_i on axis i, X_i and a_i for the axes (foot, z) and (p, z_next).

    Skew axes: the unique common normal. Intersecting axes: X_i = +-(Z_i x Z_{i+1}), a_i = 0. Parallel
    axes: the normal through ``foot`` (so d_i = 0); collinear axes: X_i = X_{i-1}, a_i = 0.
    """
    c = np.cross(z, z_next)
    if np.linalg.norm(c) > _EPS:
        w = foot - p
        b, d, e = float(z @ z_next), float(z @ w), float(z_next @ w)
        denom = 1.0 - b * b
        s, t = (b * e - d) / denom, (e - b * d) / denom
        origin, other = foot + s * z, p + t * z_next
        gap = other - origin
        if np.linalg.norm(gap) > _EPS:
            return origin, _unit(gap), float(np.linalg.norm(gap))
        x = _unit(c)
        return origin, (x if x @ x_prev >= 0 else -x), 0.0
    gap = (p - foot) - float((p - foot) @ z) * z
    if np.linalg.norm(gap) > _EPS:
        return foot.copy(), _unit(gap), float(np.linalg.norm(gap))
    return foot.copy(), x_prev.copy(), 0.0


def _base_frame(p1: np.ndarray, z1: np.ndarray, mount: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame 0 (rotation with columns X0, Y0, Z0 in root axes, origin): +Y0 up, X0 normal to Z1, on axis 1
    at the point nearest ``mount`` (the origin of the link that carries joint 1)."""
    up = np.array([0.0, 0.0, 1.0])
    across = np.cross(up, z1)
    x0 = _unit(across) if np.linalg.norm(across) > _EPS else np.array([1.0, 0.0, 0.0])
    R0 = np.column_stack([x0, up, np.cross(x0, up)])
    origin = p1 - float((p1 - mount) @ z1) * z1
    return R0, origin


def _dh_frames(points: list[np.ndarray], axes: list[np.ndarray], mount: np.ndarray
               ) -> tuple[list[np.ndarray], list[np.ndarray], list[dict[str, float]]]:
    """DH frames 0..n (rotations, origins in root axes) and each link's (alpha, a, d, theta) at q = 0."""
    n = len(axes)
    R0, o0 = _base_frame(points[0], axes[0], mount)
    rotations, origins = [R0], [o0]
    x_prev, z_prev, foot = R0[:, 0], R0[:, 2], o0
    dh: list[dict[str, float]] = []
    a_prev = 0.0
    for i in range(n):
        z = axes[i]
        if i + 1 < n:
            origin, x, a_next = _common_normal(foot, z, points[i + 1], axes[i + 1], x_prev)
        else:
            origin, x, a_next = foot.copy(), x_prev.copy(), 0.0
        dh.append({"alpha": _angle(z_prev, z, x_prev), "a": a_prev,
                   "d": float((origin - foot) @ z), "theta": _angle(x_prev, x, z)})
        rotations.append(np.column_stack([x, np.cross(z, x), z]))
        origins.append(origin)
        foot = origin + a_next * x
        x_prev, z_prev, a_prev = x, z, a_next
    return rotations, origins, dh


def _chain_moving_mass(params: SerialChainParams, names: list[str]) -> Any:
    """The chain of ``params``, unless its M(q) is singular wherever it is tried: some joint motion moves no mass or
    inertia (a massless link at the end, two massless links turning about one axis), so qdd is undefined."""
    from app.dynamics.serial_chain import SerialChain

    chain = SerialChain(params)
    worst = None
    for q in (np.zeros(chain.n), np.full(chain.n, 0.7), np.linspace(-1.1, 0.9, chain.n)):
        m = chain.mass_matrix(q)
        values, vectors = np.linalg.eigh(m)
        if values[0] > 1e-12 * max(1e-300, float(values[-1])):
            return chain
        worst = vectors[:, 0]
    joints = [names[i] for i in np.flatnonzero(np.abs(worst) > 0.1)]
    raise InputError(f"urdf: the mass matrix is singular: joint{'s' if len(joints) > 1 else ''} "
                     f"{', '.join(repr(j) for j in joints)} can move without moving any mass or inertia; give "
                     "the links they move an <inertial>")


def _shape(geometry: Any) -> tuple[str, tuple[float, float, float]] | None:
    """A URDF geometry as :class:`VisualShape`'s (shape, size), None for a mesh (or nothing)."""
    if geometry is None:
        return None
    if geometry.box is not None:
        x, y, z = (float(v) for v in _finite(geometry.box.size, "box size", (3,)))
        return "box", (x, y, z)
    if geometry.cylinder is not None:
        return "cylinder", (float(geometry.cylinder.radius), float(geometry.cylinder.length), 0.0)
    if geometry.sphere is not None:
        return "sphere", (float(geometry.sphere.radius), 0.0, 0.0)
    return None


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF's fixed-axis roll, pitch, yaw of R = Rz(yaw) Ry(pitch) Rx(roll) (at pitch = +-90 deg scipy sets
    yaw to 0 and says so; the angles still give R)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return tuple(float(a) for a in Rotation.from_matrix(R).as_euler("xyz"))  # type: ignore[return-value]


def _tidy(x: float) -> float:
    """Round-off below 1e-12 to zero (a twist of exactly 0 keeps a planar chain planar)."""
    return 0.0 if abs(x) < 1e-12 else x


# -- the conversion -----------------------------------------------------------------
def chain_from_urdf(text: str | bytes) -> UrdfArm:
    """Read a URDF description of a serial arm into :class:`SerialChainParams`.

    Parameters
    ----------
    text
        The URDF document (XML), at most :data:`MAX_URDF_BYTES`.

    Returns
    -------
    UrdfArm
        The chain's parameters with the URDF's names, joint limits and notes.

    Raises
    ------
    InputError
        With a message naming what is wrong: not XML, not a URDF, not a tree, not serial, an
        unsupported joint, a non-finite number, an impossible inertia, too many joints.
    """
    robot = _parse(text)
    root, links, children, path = _serial_path(robot)
    frames = _world_frames(root, children)
    points, axes = [], []
    for joint in path:
        T = frames[joint.child]
        axis = _finite(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), f"joint {joint.name!r} axis", (3,))
        if np.linalg.norm(axis) < _EPS:
            raise InputError(f"urdf: joint {joint.name!r} has a zero axis")
        points.append(T[:3, 3])
        axes.append(_unit(T[:3, :3] @ axis))
    rotations, origins, dh = _dh_frames(points, axes, frames[path[0].parent][:3, 3])

    bodies = [_body_links(j.child, children) for j in path]
    notes: list[str] = []
    fixed_links = [name for body in bodies for name in body[1:] if links[name].inertial is not None]
    if fixed_links:
        notes.append(f"links fixed to a moving one are part of its body: {', '.join(fixed_links)}")

    link_params = []
    for i, joint in enumerate(path):
        m, com, inertia = _mass_properties(bodies[i], links, frames)
        R, o = rotations[i + 1], origins[i + 1]
        dyn = joint.dynamics
        viscous = float(_finite(dyn.damping, f"joint {joint.name!r} damping")) if dyn and dyn.damping else 0.0
        coulomb = float(_finite(dyn.friction, f"joint {joint.name!r} friction")) if dyn and dyn.friction else 0.0
        I = R.T @ inertia @ R
        try:
            link_params.append(LinkParams(
                alpha=_tidy(dh[i]["alpha"]), a=_tidy(dh[i]["a"]), d=_tidy(dh[i]["d"]), theta=_tidy(dh[i]["theta"]),
                joint=_MOVING[joint.type], mass=m,
                com=tuple(_tidy(float(x)) for x in R.T @ (com - o)) if m > 0 else (0.0, 0.0, 0.0),
                inertia=tuple(tuple(_tidy(float(v)) for v in row) for row in 0.5 * (I + I.T)),
                viscous=viscous, coulomb=coulomb))
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
            raise InputError(f"urdf: the body of joint {joint.name!r} ({', '.join(bodies[i])}): {problems}") from None

    # The tool point: of the links hung on the last body (flange, tool, TCP frames), the end link farthest
    # from the last joint's DH origin; the moving link's own origin when nothing hangs on it.
    last = bodies[-1]
    ends = [name for name in last if not any(j.type == "fixed" for j in children[name])]
    tool_link = max(ends, key=lambda name: float(np.linalg.norm(frames[name][:3, 3] - origins[-1])))
    tool_w = frames[tool_link][:3, 3]
    tool = rotations[-1].T @ (tool_w - origins[-1])
    notes.append(f"tool point: the origin of link {tool_link!r}")
    # The visuals: boxes, cylinders and spheres move with their body's DH frame (the base's: frame 0).
    visuals, meshes = [], 0
    owners = [(0, _body_links(root, children))] + [(i + 1, body) for i, body in enumerate(bodies)]
    colors = {m.name: m.color for m in robot.materials if m.name and m.color is not None}
    for i, names in owners:
        F_inv = np.linalg.inv(np.block([[rotations[i], origins[i][:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
        for name in names:
            for vis in links[name].visuals:
                shape = _shape(vis.geometry)
                if shape is None:
                    meshes += vis.geometry is not None and vis.geometry.mesh is not None
                    continue
                T = F_inv @ frames[name] @ _origin(vis.origin, f"link {name!r} visual")
                color = None
                if vis.material is not None:
                    c = vis.material.color if vis.material.color is not None else colors.get(vis.material.name)
                    color = None if c is None else tuple(float(x) for x in _finite(c.rgba, f"link {name!r} colour", (4,)))
                try:
                    visuals.append(VisualShape(link=i, shape=shape[0], size=shape[1], xyz=tuple(float(x) for x in T[:3, 3]),
                                               rpy=_rpy(T[:3, :3]), color=color))
                except ValidationError as exc:
                    raise InputError(f"urdf: a visual of link {name!r}: {exc.errors()[0]['msg']}") from None
    if meshes:
        notes.append(f"{meshes} mesh visual{'s are' if meshes > 1 else ' is'} not drawn (a URDF upload carries "
                     "no mesh files); boxes, cylinders and spheres are")
    limits = [{"lower": getattr(j.limit, "lower", None), "upper": getattr(j.limit, "upper", None),
               "velocity": getattr(j.limit, "velocity", None), "effort": getattr(j.limit, "effort", None)}
              for j in path]
    if any(v is not None for lim in limits for v in lim.values()):
        notes.append("joint limits are listed but not enforced by the simulation")
    params = SerialChainParams(links=link_params, gravity=(0.0, -_URDF_GRAVITY, 0.0),
                               tool=tuple(_tidy(float(x)) for x in tool), task=None, visuals=visuals)
    chain = _chain_moving_mass(params, [j.name for j in path])
    params = params.model_copy(update={"task": chain.task})  # the chain's own choice, written out
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = rotations[0], origins[0]
    return UrdfArm(name=robot.name, params=params, joint_names=[j.name for j in path],
                   link_names=bodies, base=base, limits=limits, notes=notes)
