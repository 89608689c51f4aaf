"""meshcat scenes and animations for every plant, as JSON-able command lists.

meshcat's :class:`~meshcat.Visualizer` normally talks to a ZeroMQ server; here
it is given a stand-in window whose ``send`` records each command's lowered
dict, so no server is started and the commands go to the browser as JSON.

Drawing conventions (all lengths in metres):

* the planar arms of the chapter live in their own x-y plane with gravity
  along -y; the root node ``/lab`` turns that plane upright (model y -> world z);
* ``chain``: an :class:`~app.arms.base.Arm` drawn from
  :meth:`Arm.joint_positions` -- a box per link, a sphere per joint, the tool point; a serial chain's
  own ``visuals`` (a URDF's boxes, cylinders, spheres) as well, each moving with its link's frame;
* ``pendulum``: a non-arm plant with angular coordinates (the 1-DOF exercise
  systems, Example 10.3's kind of link), links hanging down at q = 0;
* ``springs``: ``mass_spring_block`` / ``two_mass_system`` -- blocks sliding along
  x, each spring a thin box stretched between its ends;
* ``slider``: any other plant whose coordinates are lengths -- blocks on a rail.

The desired motion (``q_d``) is drawn as a translucent ghost of the same
bodies, and the tool (or last block) path as a line.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Optional, Sequence

import numpy as np

import meshcat
import meshcat.geometry as g
import umsgpack
from scipy.spatial.transform import Rotation
from meshcat.animation import Animation

from app.arms.base import Arm, InputError, Model

__all__ = ["Drawing", "drawing_for", "scene_commands", "animation_commands", "viz_commands", "standalone_html",
           "resample", "ROOT", "MAX_FRAMES"]

#: Root node of everything this module draws.
ROOT = "/lab"
#: Most animation keyframes (longer runs get a lower frame rate).
MAX_FRAMES = 1200

_LINK = 0x3B6EA5
_JOINT = 0x2F3640
_TOOL = 0xE07A1F
_GHOST = 0x2AA876
_PAYLOAD = 0xB03A48
_BASE = 0x8A939E
_SPRING = 0x6C7A89
_SPRING_MODELS = ("mass_spring_block", "two_mass_system")


class _Recorder:
    """Stand-in for meshcat's ViewerWindow: keeps each command's lowered dict."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        lowered = command.lower()
        # animations hold only Python floats and ints already; walking them would be slow
        self.commands.append(lowered if lowered.get("type") == "set_animation" else _jsonable(lowered))


def _jsonable(x: Any) -> Any:
    """Lowered meshcat data -> plain JSON: msgpack Ext arrays (float32 buffers) become lists."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, umsgpack.Ext):
        return [round(float(v), 5) for v in np.frombuffer(x.data, dtype=np.float32)]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _translation(p: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=np.float64)
    return T


def _quat_x_to(d: Sequence[float]) -> tuple[float, float, float, float]:
    """Shortest-arc rotation taking the x axis onto direction d, as three.js's (x, y, z, w).

    Written out by hand (no numpy) because it runs once per body per frame.
    """
    dx, dy, dz = float(d[0]), float(d[1]), float(d[2])
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n < 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    dx, dy, dz = dx / n, dy / n, dz / n
    # axis = x_hat cross d = (0, -dz, dy), w = 1 + x_hat . d, then normalise
    qx, qy, qz, qw = 0.0, -dz, dy, 1.0 + dx
    m = math.sqrt(qy * qy + qz * qz + qw * qw)
    if m < 1e-9:  # d = -x: half a turn about z
        return (0.0, 0.0, 1.0, 0.0)
    return (qx / m, qy / m, qz / m, qw / m)


def _quat_of(R: np.ndarray) -> tuple[float, float, float, float]:
    """The three.js quaternion (x, y, z, w) of a rotation matrix (scipy's, scalar last as three.js has it)."""
    return tuple(float(x) for x in Rotation.from_matrix(R).as_quat())  # type: ignore[return-value]


def _matrix(pos: Sequence[float], quat: Sequence[float], scale_x: float = 1.0) -> np.ndarray:
    """Homogeneous transform from a position, a three.js quaternion (x, y, z, w) and an x-scale."""
    x, y, z, w = quat
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    T = np.eye(4)
    T[:3, :3] = R @ np.diag([scale_x, 1.0, 1.0])
    T[:3, 3] = np.asarray(pos, dtype=np.float64)
    return T


_ID_Q = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Pose:
    """Where one body is: position [m], orientation (three.js quaternion x, y, z, w), length along x [m]."""

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = _ID_Q
    length: float = 1.0


@dataclass(frozen=True)
class Drawing:
    """How one plant is drawn: its kind, body sizes and the map q -> body poses.

    Build it with :func:`drawing_for`.
    """

    model: Model
    kind: Literal["chain", "pendulum", "springs", "slider"]
    size: float = field(default=1.0, metadata={"doc": "overall size [m] (arm reach), scales widths and radii"})
    lengths: tuple[float, ...] = ()

    @property
    def n(self) -> int:
        return self.model.n

    # -- geometry ----------------------------------------------------------------
    def points(self, q: np.ndarray) -> np.ndarray:
        """Key points (k, 3) in the model plane: joints and tool (chain, pendulum) or block centres."""
        q = np.asarray(q, dtype=np.float64)
        if self.kind == "chain":
            return np.asarray(self.model.joint_positions(q), dtype=np.float64)
        if self.kind == "pendulum":
            angles = np.cumsum(q)  # each link's angle from straight down
            steps = np.column_stack([np.sin(angles), -np.cos(angles), np.zeros(len(q))]) * np.array(self.lengths)[:, None]
            return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
        rest = self.rest_positions()
        return np.column_stack([rest + q, np.zeros(self.n), np.zeros(self.n)])

    def rest_positions(self) -> np.ndarray:
        """Block centres at q = 0 along x [m] (springs: 1 m apart from the wall at x = 0)."""
        if self.kind == "springs":
            return np.arange(1, self.n + 1, dtype=np.float64)
        return np.zeros(self.n)  # sliders: each block on its own rail, centred at x = 0

    @property
    def block(self) -> float:
        return 0.3

    def bodies(self, q: np.ndarray) -> dict[str, Pose]:
        """Pose of every moving body at q, keyed by its node name below robot/ or ghost/.

        ``link{i}`` nodes hold a link (a box ``length`` long along the node's x
        axis) and the sphere of the joint at its start; ``tool`` is the tool
        point; ``mass{i}`` a block; ``spring{i}`` a spring ``length`` long.
        """
        p = self.points(q).tolist()
        out: dict[str, Pose] = {}
        if self.kind in ("chain", "pendulum"):
            for i in range(len(p) - 1):
                a, b = p[i], p[i + 1]
                d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
                out[f"link{i + 1}"] = Pose(tuple(a), _quat_x_to(d), math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2))
            out["tool"] = Pose(tuple(p[-1]))
            shapes = self.visuals
            if shapes:  # a chain's own shapes (a URDF's visuals), each moving with its link's frame
                frames = self.model.frame_poses(q)
                for k, v in enumerate(shapes):
                    T = frames[v.link] @ v.transform()
                    out[f"shape{k}"] = Pose(tuple(float(x) for x in T[:3, 3]), _quat_of(T[:3, :3]))
            return out
        if self.kind == "slider":  # blocks on parallel rails, one per coordinate
            for i in range(self.n):
                out[f"mass{i + 1}"] = Pose((p[i][0], 0.0, -0.5 * i))
            return out
        left = 0.0  # springs: wall at x = 0, then spring_i from the previous block's face to block i's face
        h = self.block / 2
        for i in range(self.n):
            x = p[i][0]
            out[f"spring{i + 1}"] = Pose((left, 0.0, 0.0), _ID_Q, max(x - h - left, 1e-3))
            out[f"mass{i + 1}"] = Pose((x, 0.0, 0.0))
            left = x + h
        return out

    @property
    def visuals(self) -> list[Any]:
        """The chain's :class:`~app.dynamics.serial_chain.VisualShape` list (empty for every other plant)."""
        return list(getattr(self.model.params, "visuals", None) or []) if self.kind == "chain" else []

    def trace_point(self, q: np.ndarray) -> np.ndarray:
        """The point whose path is drawn: the tool point, or the last block's centre."""
        return self.points(q)[-1]


def _lengths_from_params(model: Model) -> tuple[float, ...]:
    params = model.params.model_dump()
    out = []
    for i in range(model.n):
        v = params.get(f"l{i + 1}", params.get("l") if model.n == 1 else None)
        out.append(float(v) if isinstance(v, (int, float)) and v > 0 else 0.5)
    return tuple(out)


def drawing_for(model: Model) -> Drawing:
    """Choose how to draw ``model`` (see the module docstring)."""
    if isinstance(model, Arm):
        lengths = tuple(float(x) for x in model.link_lengths())
        return Drawing(model, "chain", size=max(float(model.reach()), 0.3), lengths=lengths)
    if model.name in _SPRING_MODELS:
        return Drawing(model, "springs", size=float(model.n + 0.5))
    if model.angular:
        lengths = _lengths_from_params(model)
        return Drawing(model, "pendulum", size=max(sum(lengths), 0.3), lengths=lengths)
    return Drawing(model, "slider", size=1.0)


def _materials(ghost: bool) -> dict[str, Any]:
    if ghost:  # the desired motion: one green, see-through, against the solid blue arm
        m = g.MeshLambertMaterial(color=_GHOST, opacity=0.38, transparent=True, depthWrite=False)
        return {"link": m, "joint": m, "tool": m, "mass": m, "spring": m, "payload": m}
    return {"link": g.MeshLambertMaterial(color=_LINK), "joint": g.MeshLambertMaterial(color=_JOINT),
            "tool": g.MeshLambertMaterial(color=_TOOL), "mass": g.MeshLambertMaterial(color=_LINK),
            "spring": g.MeshLambertMaterial(color=_SPRING), "payload": g.MeshLambertMaterial(color=_PAYLOAD)}


def _payload_mass(model: Model) -> float:
    """The plant's payload at the tool [kg] (``payload_mass`` of its parameters), 0 without one."""
    m = getattr(model.params, "payload_mass", 0.0)
    return float(m) if isinstance(m, (int, float)) and np.isfinite(m) else 0.0


def _add_bodies(vis: Any, d: Drawing, group: str, q: np.ndarray, ghost: bool) -> None:
    """set_object for every body of ``d`` under ``group`` and its pose at q."""
    mat = _materials(ghost)
    w = 0.04 * d.size if d.kind in ("chain", "pendulum") else 0.02
    r = 0.045 * d.size
    for name, pose in d.bodies(q).items():
        node = vis[f"{group}/{name}"]
        if name.startswith("link") or name.startswith("spring"):
            # a unit box along x, stretched to the length and shifted to start at the node's origin
            node["body"].set_object(g.Box([1.0, w, w]), mat["link" if name.startswith("link") else "spring"])
            node["body"].set_transform(_matrix([pose.length / 2, 0.0, 0.0], _ID_Q, pose.length))
            if name.startswith("link"):
                node["joint"].set_object(g.Sphere(r), mat["joint"])
        elif name == "tool":
            node["body"].set_object(g.Sphere(0.8 * r), mat["tool"])
            m = _payload_mass(d.model)
            if m > 0:  # the payload (e.g. the programming exercise's 1 kg): a block at the tool, its size ~ mass^(1/3)
                side = min(0.5 * d.size, 2.2 * r * (1.0 + m) ** (1 / 3))
                node["payload"].set_object(g.Box([side, side, side]), mat["payload"])
        elif name.startswith("mass"):
            b = d.block
            node["body"].set_object(g.Box([b, b, b]), mat["mass"])
        elif name.startswith("shape"):
            _add_shape(node, d.visuals[int(name[5:])], mat["link"] if ghost else None)
        node.set_transform(_matrix(pose.position, pose.quaternion))


def _add_shape(node: Any, v: Any, ghost_material: Any) -> None:
    """A chain's visual shape in its node's frame: box, sphere, or a cylinder along z (meshcat's is along y)."""
    if ghost_material is not None:
        material = ghost_material
    elif v.color is not None:
        r, gr, b, a = v.color
        material = g.MeshLambertMaterial(color=(int(255 * r) << 16) + (int(255 * gr) << 8) + int(255 * b),
                                         opacity=a, transparent=a < 1.0)
    else:
        material = g.MeshLambertMaterial(color=_LINK, opacity=0.85, transparent=True)
    if v.shape == "box":
        node["body"].set_object(g.Box(list(v.size)), material)
    elif v.shape == "sphere":
        node["body"].set_object(g.Sphere(v.size[0]), material)
    else:
        node["body"].set_object(g.Cylinder(v.size[1], v.size[0]), material)
        node["body"].set_transform(np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]]))


def _static(vis: Any, d: Drawing) -> None:
    base = vis[f"{ROOT}/base"]
    s = d.size
    if d.kind in ("chain", "pendulum"):
        # a squat pedestal just behind the arm's plane (model z), its top at the first joint
        base["pedestal"].set_object(g.Box([0.25 * s, 0.12 * s, 0.08 * s]), g.MeshLambertMaterial(color=_BASE))
        base["pedestal"].set_transform(_translation([0.0, -0.06 * s, -0.06 * s]))
    elif d.kind == "springs":
        base["wall"].set_object(g.Box([0.05, 0.6, 0.6]), g.MeshLambertMaterial(color=_BASE))
        base["wall"].set_transform(_translation([-0.025, 0.1, 0.0]))
        base["floor"].set_object(g.Box([d.n + 1.5, 0.02, 0.5]), g.MeshLambertMaterial(color=_BASE))
        base["floor"].set_transform(_translation([(d.n + 1.5) / 2, -d.block / 2 - 0.01, 0.0]))
    else:
        for i in range(d.n):
            base[f"rail{i + 1}"].set_object(g.Box([3.0, 0.02, 0.06]), g.MeshLambertMaterial(color=_BASE))
            base[f"rail{i + 1}"].set_transform(_translation([0.0, -d.block / 2 - 0.01, -0.5 * i]))


def _new_vis() -> tuple[Any, _Recorder]:
    rec = _Recorder()
    return meshcat.Visualizer(window=rec), rec


def _check_q(d: Drawing, q: Any, name: str) -> np.ndarray:
    v = np.asarray(q, dtype=np.float64)
    if v.shape != (d.n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name}: needs {d.n} finite value(s) for model {d.model.name!r}, got {np.shape(v)}")
    return v


#: Vertical field of view of meshcat's default camera [deg], and the narrowest width / height of the 3-D
#: pane the framing allows for (a phone's; a desktop's is wider and only gains side room).
CAMERA_FOV_DEG = 75.0
PANE_ASPECT = 1.3


def frame_view(points: np.ndarray, size: float) -> tuple[np.ndarray, float]:
    """Where the camera looks and how far away it is, so that ``points`` fill the 3-D view.

    Parameters
    ----------
    points
        (k, 3) points in the model plane that must be in view (every body over the run, and the base).
    size
        The drawing's overall size [m]: sets a smallest window (a still arm is not zoomed into).

    Returns
    -------
    (centre, distance)
        The centre of their bounding box (model coordinates) and the camera's distance from the plane of
        motion: the box's half height over tan(fov/2), or its half width over that times the aspect, with
        15 % room.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 0.25 * size)
    tan = math.tan(math.radians(CAMERA_FOV_DEG / 2))
    distance = 1.15 * max(half[1] / tan, half[0] / (tan * PANE_ASPECT))
    return centre, float(distance + 0.1 * size)  # + the depth of the bodies in front of the plane


def scene_commands(model: Model, q: Optional[Sequence[float]] = None,
                   q_d: Optional[Sequence[float]] = None, extent: Any = None) -> list[dict[str, Any]]:
    """Commands that draw ``model`` at pose ``q`` (default zeros) with its ghost at ``q_d`` (default q).

    The scene replaces whatever was under ``/lab``; the camera is put in front of the plane of motion,
    framed (:func:`frame_view`) on ``extent`` ((k, 3) model-plane points that must be in view, e.g. every
    body over a run: :func:`viz_commands` passes them), else on the two poses and the base.
    """
    d = drawing_for(model)
    q0 = _check_q(d, np.zeros(d.n) if q is None else q, "q")
    qg = _check_q(d, q0 if q_d is None else q_d, "q_d")
    vis, rec = _new_vis()
    vis[ROOT].delete()
    # model y (up in the book's figures) -> world z (meshcat's camera orbits a z-up world), and the
    # middle of the drawing at the world origin, where the camera looks
    pts = np.vstack([d.points(q0), d.points(qg), np.zeros((1, 3))] + ([] if extent is None else [extent]))
    if d.kind == "slider":  # the rails are 3 m long, one behind the other
        pts = np.vstack([pts, [[-1.5, 0.0, 0.0], [1.5, 0.0, 0.0]]])
    centre, dist = frame_view(pts, d.size)
    R = np.array([[1.0, 0, 0, -centre[0]], [0, 0, -1.0, 0], [0, 1.0, 0, -centre[1]], [0, 0, 0, 1.0]])
    vis[ROOT].set_transform(R)
    _static(vis, d)
    _add_bodies(vis, d, f"{ROOT}/robot", q0, ghost=False)
    _add_bodies(vis, d, f"{ROOT}/ghost", qg, ghost=True)
    vis["/Axes"].set_property("visible", False)
    vis["/Grid"].set_property("visible", False)  # its x-y floor would cut through the upright plane of motion
    vis["/Background"].set_property("top_color", [0.97, 0.975, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.83, 0.87])
    # camera in front of the plane of motion (world -y), a little above and to the right
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.12 * dist, 0.2 * dist, dist])
    return rec.commands


def resample(t: Sequence[float], q: Any, fps: float, max_frames: int = MAX_FRAMES) -> tuple[np.ndarray, np.ndarray, float]:
    """Linear interpolation of q(t) on a uniform grid of at most ``fps`` frames per second.

    Returns ``(times, q_frames, fps_used)``; the frame rate is lowered so that
    there are at most ``max_frames`` frames.
    """
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if t.ndim != 1 or len(t) < 1 or q.ndim != 2 or q.shape[0] != len(t):
        raise InputError(f"t and q: need matching lengths (t has {np.shape(t)}, q has {np.shape(q)})")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError("t and q: must be finite numbers")
    if np.any(np.diff(t) < 0):
        raise InputError("t: must be non-decreasing")
    span = float(t[-1] - t[0])
    fps = float(min(fps, (max_frames - 1) / span)) if span > 0 else float(fps)
    count = int(math.floor(span * fps + 1e-9)) + 1
    times = t[0] + np.arange(count, dtype=np.float64) / fps
    frames = np.column_stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])])
    return times, frames, fps


def _path_line(points: np.ndarray, color: int) -> Any:
    return g.Line(g.PointsGeometry(np.ascontiguousarray(points.T, dtype=np.float32)),
                  g.LineBasicMaterial(color=color, linewidth=2))


def animation_commands(model: Model, t: Sequence[float], q: Any, q_d: Any = None,
                       fps: float = 60.0) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The animation of a run: robot bodies along q(t), ghost along q_d(t), paths as lines.

    Parameters
    ----------
    model
        The plant drawn (the scene must have been built by :func:`scene_commands` for it).
    t, q, q_d
        Sample times [s] and positions (len(t) x n), e.g. a simulation response's
        ``t``, ``q`` and ``q_d``; resampled to ``fps``.
    fps
        Keyframes per second of simulated time (the clip plays in real time).

    Returns
    -------
    (commands, info)
        ``info`` has ``fps``, ``frames``, ``t0`` and ``duration`` [s] of the clip.
    """
    d = drawing_for(model)
    if not (0 < fps <= 240):
        raise InputError(f"fps: must be in (0, 240], got {fps}")
    times, frames, fps_used = resample(t, q, fps)
    if frames.shape[1] != d.n:
        raise InputError(f"q: needs {d.n} column(s) for model {model.name!r}, got {frames.shape[1]}")
    ghost_frames = None
    if q_d is not None:
        _, ghost_frames, _ = resample(t, q_d, fps_used)
        if ghost_frames.shape[1] != d.n:
            raise InputError(f"q_d: needs {d.n} column(s) for model {model.name!r}, got {ghost_frames.shape[1]}")
    vis, rec = _new_vis()
    anim = Animation(default_framerate=fps_used)
    groups = [("robot", frames)] + ([("ghost", ghost_frames)] if ghost_frames is not None else [])
    for group, qs in groups:
        poses = [d.bodies(qk) for qk in qs]
        for name in poses[0]:
            lengths = [p[name].length for p in poses]
            varying = max(lengths) - min(lengths) > 1e-6
            rotates = name.startswith(("link", "shape"))
            for k, p in enumerate(poses):
                pose = p[name]
                with anim.at_frame(vis, k) as f:
                    node = f[f"{ROOT}/{group}/{name}"]
                    # 4 decimals: 0.1 mm and 1e-4 in a quaternion, far below what a screen shows
                    node.set_property("position", "vector3", [round(v, 4) for v in pose.position])
                    if rotates:
                        node.set_property("quaternion", "quaternion", [round(v, 4) for v in pose.quaternion])
                    if varying:  # a prismatic link or a spring: stretch the body, keep it starting at the node
                        f[f"{ROOT}/{group}/{name}/body"].set_property("scale", "vector3", [round(pose.length, 4), 1.0, 1.0])
                        f[f"{ROOT}/{group}/{name}/body"].set_property("position", "vector3",
                                                                       [round(pose.length / 2, 4), 0.0, 0.0])
    # static paths of the tracked point (tool / last block)
    vis[f"{ROOT}/paths"].delete()
    actual = np.array([d.trace_point(qk) for qk in frames])
    if len(actual) >= 2 and d.kind in ("chain", "pendulum"):
        vis[f"{ROOT}/paths/actual"].set_object(_path_line(actual, _TOOL))
        if ghost_frames is not None:
            desired = np.array([d.trace_point(qk) for qk in ghost_frames])
            vis[f"{ROOT}/paths/desired"].set_object(_path_line(desired, _GHOST))
    vis.set_animation(anim, play=False, repetitions=1)
    cmds = rec.commands
    info = {"fps": fps_used, "frames": int(len(times)), "t0": float(times[0]),
            "duration": float((len(times) - 1) / fps_used)}
    return cmds, info


def viz_commands(model: Model, t: Sequence[float], q: Any, q_d: Any = None,
                 fps: float = 60.0) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Scene (at the first sample) followed by the animation: everything a fresh viewer needs."""
    q_arr = np.asarray(q, dtype=np.float64)
    qd_arr = None if q_d is None else np.asarray(q_d, dtype=np.float64)
    if q_arr.ndim != 2 or len(q_arr) == 0:
        raise InputError(f"q: needs a list of samples, got shape {q_arr.shape}")
    # frame the camera on everything the run will show: every body, actual and desired, over up to 200 samples
    d = drawing_for(model)
    runs = [q_arr] + ([qd_arr] if qd_arr is not None and qd_arr.ndim == 2 and len(qd_arr) else [])
    extent = [d.points(row) for a in runs if a.shape[1] == d.n
              for row in a[:: max(1, len(a) // 200)] if np.all(np.isfinite(row))]
    scene = scene_commands(model, q_arr[0], None if qd_arr is None or len(qd_arr) == 0 else qd_arr[0],
                           np.vstack(extent) if extent else None)
    anim, info = animation_commands(model, t, q_arr, qd_arr, fps)
    return scene + anim, info


def standalone_html(commands: list[dict[str, Any]], viewer_js: str, title: str = "3-D animation",
                    info: Optional[dict[str, Any]] = None) -> str:
    """A self-contained HTML page: meshcat's viewer JS inlined, then ``commands`` fed to it and played.

    Works offline (no server, no network); the animation controls are the
    viewer's own (its "Animations" folder) plus a Replay button.
    """
    payload = json.dumps(commands, separators=(",", ":")).replace("</", "<\\/")
    meta = json.dumps(info or {}, separators=(",", ":")).replace("</", "<\\/")
    safe_js = viewer_js.replace("</script", "<\\/script")
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>html,body{{margin:0;height:100%;font-family:system-ui,sans-serif}}#viewer{{position:absolute;inset:0}}
#bar{{position:absolute;left:8px;bottom:8px;z-index:10;background:#fffd;padding:6px 10px;border-radius:6px}}</style>
</head><body><div id="viewer" aria-label="3-D view"></div>
<div id="bar"><strong>{html.escape(title)}</strong> <button id="replay" type="button">Replay</button></div>
<script>{safe_js}</script>
<script id="commands" type="application/json">{payload}</script>
<script id="info" type="application/json">{meta}</script>
<script>
const viewer = new MeshCat.Viewer(document.getElementById("viewer"));
for (const c of JSON.parse(document.getElementById("commands").textContent)) viewer.handle_command(c);
const play = () => {{ viewer.animator.reset && viewer.animator.reset(); viewer.animator.play(); }};
document.getElementById("replay").addEventListener("click", play);
play();
</script></body></html>
"""
