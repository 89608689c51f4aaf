"""URDF import (issue 21): a URDF serial arm becomes a SerialChain with the same dynamics.

The URDFs here are written from chains of known modified-DH parameters, each URDF link frame placed
anywhere on its joint's axis, turned at random, the whole arm turned about the vertical and moved,
inertias given in frames turned at random again. Joint-space dynamics (M, V, G of eq. 10.12) do not
depend on the choice of frames, so the chain read back must have exactly the original's dynamics:
the bound 1e-9 relative is round-off of a few dozen 3x3 products and trigonometric round trips
(rpy to matrices and back), far above double precision and far below any modelling difference.
The kinematics are checked against yourdfpy's own forward kinematics (a second implementation).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.arms.base import InputError
from app.dynamics import SerialChain, ThreeLinkArm
from app.dynamics.puma560 import PUMA_560_LINKS, Puma560
from app.dynamics.urdf import chain_from_urdf
from app.dynamics.serial_chain import LinkParams, three_link_chain

# Lab frame 0 (+Y up) to URDF coordinates (+z up).
_LAB_TO_URDF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF's fixed-axis roll, pitch, yaw of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _origin(T: np.ndarray) -> str:
    return (f'<origin xyz="{" ".join(repr(float(v)) for v in T[:3, 3])}" '
            f'rpy="{" ".join(repr(float(v)) for v in _rpy(T[:3, :3]))}"/>')


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def _inertial(m: float, com: np.ndarray, inertia: np.ndarray, S: np.ndarray, rng: np.random.Generator) -> str:
    """The <inertial> of a body whose DH-frame com/inertia are given, in a link frame S (DH -> link)."""
    Sinv = np.linalg.inv(S)
    Q = _random_rotation(rng)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q, (Sinv @ np.append(com, 1.0))[:3]
    I = Q.T @ Sinv[:3, :3] @ inertia @ Sinv[:3, :3].T @ Q
    entries = " ".join(f'i{name}="{float(I[a, b])!r}"' for name, a, b in
                       (("xx", 0, 0), ("xy", 0, 1), ("xz", 0, 2), ("yy", 1, 1), ("yz", 1, 2), ("zz", 2, 2)))
    return f'<inertial>{_origin(T)}<mass value="{float(m)!r}"/><inertia {entries}/></inertial>'



def urdf_of_chain(chain: SerialChain, seed: int = 0, *, split: int | None = None) -> str:
    """A URDF of ``chain`` (no payload) with random link frames; ``split`` moves link k's mass onto a
    link fixed to it (the converter must merge it back)."""
    rng = np.random.default_rng(seed)
    n = chain.n
    poses = chain.frame_poses(np.zeros(n))                      # DH frames in lab frame 0, q = 0
    world = np.eye(4)
    world[:3, :3] = _rot("z", rng.uniform(-math.pi, math.pi)) @ _LAB_TO_URDF
    world[:3, 3] = rng.normal(size=3)
    frames = [np.eye(4)]                                        # URDF link frames in URDF root coordinates
    parts = [f'<robot name="generated"><link name="base"/>']
    for i in range(1, n + 1):
        link = chain.params.links[i - 1]
        S = np.eye(4)                                           # DH frame i -> URDF link i: on the axis
        S[:3, :3], S[:3, 3] = _random_rotation(rng), (0.0, 0.0, rng.uniform(-0.3, 0.3))
        F = world @ poses[i] @ S
        axis = np.linalg.inv(S)[:3, :3] @ np.array([0.0, 0.0, 1.0])
        com, inertia = np.array(link.com), np.array(link.inertia)
        body = _inertial(link.mass, com, inertia, S, rng) if link.mass or inertia.any() else ""
        extra = ""
        if split == i and body:
            body = ""                                           # all of it on a link fixed to this one
            H = np.eye(4)
            H[:3, :3], H[:3, 3] = _random_rotation(rng), rng.normal(size=3) * 0.1
            extra = (f'<link name="l{i}_mass">{_inertial(link.mass, com, inertia, S @ H, rng)}</link>'
                     f'<joint name="fix{i}" type="fixed"><parent link="l{i}"/><child link="l{i}_mass"/>'
                     f'{_origin(H)}</joint>')
        kind = "prismatic" if link.joint == "prismatic" else rng.choice(["revolute", "continuous"])
        limit = '<limit lower="-3" upper="3" effort="100" velocity="5"/>' if kind != "continuous" else ""
        parts.append(f'<link name="l{i}">{body}</link>'
                     f'<joint name="j{i}" type="{kind}"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>'
                     f'<child link="l{i}"/>{_origin(np.linalg.inv(frames[-1]) @ F)}'
                     f'<axis xyz="{" ".join(repr(float(v)) for v in axis)}"/>{limit}'
                     f'<dynamics damping="{float(link.viscous)!r}" friction="{float(link.coulomb)!r}"/></joint>{extra}')
        frames.append(F)
    tool = np.eye(4)
    tool[:3, :3], tool[:3, 3] = _random_rotation(rng), (np.linalg.inv(frames[-1] @ np.eye(4))
                                                         @ world @ poses[n] @ np.append(chain.params.tool, 1.0))[:3]
    parts.append(f'<link name="tool0"/><joint name="flange" type="fixed"><parent link="l{n}"/>'
                 f'<child link="tool0"/>{_origin(tool)}</joint></robot>')
    return "".join(parts)


def _random_states(n: int, rng: np.random.Generator, k: int = 5):
    for _ in range(k):
        yield rng.uniform(-math.pi, math.pi, n), rng.normal(size=n), rng.normal(size=n)


def _same_dynamics(a: SerialChain, b: SerialChain, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    for q, qd, qdd in _random_states(a.n, rng):
        M_a, M_b = a.mass_matrix(q), b.mass_matrix(q)
        assert np.allclose(M_b, M_a, rtol=0, atol=1e-9 * np.abs(M_a).max())
        tau_a, tau_b = a.rnea(q, qd, qdd), b.rnea(q, qd, qdd)
        assert np.allclose(tau_b, tau_a, rtol=0, atol=1e-9 * max(1.0, np.abs(tau_a).max()))
        G_a = a.gravity(q)
        assert np.allclose(b.gravity(q), G_a, rtol=0, atol=1e-9 * max(1.0, np.abs(G_a).max()))


def _puma(**changes) -> SerialChain:
    return Puma560(dict(changes))


def _mixed_chain() -> SerialChain:
    """Skew, intersecting and parallel axes, a prismatic joint, offsets, full inertia tensors, friction."""
    I = ((0.02, 0.001, -0.002), (0.001, 0.03, 0.0005), (-0.002, 0.0005, 0.025))
    return SerialChain(dict(links=[
        LinkParams(alpha=0.0, a=0.0, d=0.0, theta=0.0, mass=2.0, com=(0.1, 0.02, 0.05), inertia=I, viscous=0.3),
        LinkParams(alpha=-1.1, a=0.25, d=0.1, theta=0.4, mass=1.5, com=(0.2, -0.01, 0.0), inertia=I),
        LinkParams(alpha=0.0, a=0.4, d=-0.05, theta=-0.3, mass=1.2, com=(0.15, 0.0, 0.03), inertia=I, coulomb=0.2),
        LinkParams(alpha=math.pi / 2, a=0.0, d=0.2, theta=0.1, joint="prismatic", mass=0.8, com=(0.0, 0.05, 0.1),
                   inertia=I),
        LinkParams(alpha=0.7, a=0.05, d=0.1, theta=0.0, mass=0.5, com=(0.01, 0.01, 0.02), inertia=I),
    ], gravity=(0.0, -9.81, 0.0), tool=(0.05, 0.0, 0.12), task="position"))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("make", [_puma, _mixed_chain], ids=["puma_560", "mixed"])
def test_a_urdf_written_from_a_chain_reads_back_with_the_same_dynamics(make, seed):
    chain = make()
    arm = chain_from_urdf(urdf_of_chain(chain, seed))
    back = SerialChain(arm.params)
    assert back.n == chain.n
    assert [link.joint for link in back.params.links] == [link.joint for link in chain.params.links]
    _same_dynamics(chain, back)
    assert np.allclose(back.coulomb_level(), chain.coulomb_level())
    rng = np.random.default_rng(seed)
    q, qd, _ = next(_random_states(chain.n, rng))
    assert np.allclose(back.smooth_friction(q, qd), chain.smooth_friction(q, qd))
    assert arm.joint_names == [f"j{i}" for i in range(1, chain.n + 1)]


def test_the_three_link_arm_from_a_urdf_equals_the_closed_form():
    """The programming exercise's arm written as a URDF has ThreeLinkArm's M, V and G (Craig's closed form)."""
    closed = ThreeLinkArm(dict(g=9.81))
    chain = three_link_chain(dict(g=9.81))
    arm = chain_from_urdf(urdf_of_chain(chain, seed=3))
    back = SerialChain(arm.params)
    assert back.params.is_planar()                   # all twists came back exactly 0: a planar chain
    assert back.task == "planar_pose"                # (x, y, phi), the programming exercise's task
    rng = np.random.default_rng(4)
    for q, qd, qdd in _random_states(3, rng):
        assert np.allclose(back.mass_matrix(q), closed.mass_matrix(q), rtol=0, atol=1e-10)
        assert np.allclose(back.velocity_terms(q, qd), closed.velocity_terms(q, qd), rtol=0, atol=1e-10)
        assert np.allclose(back.gravity(q), closed.gravity(q), rtol=0, atol=1e-9)


def test_links_fixed_to_a_moving_link_are_merged_into_its_body():
    chain = _mixed_chain()
    for k in (2, 5):
        arm = chain_from_urdf(urdf_of_chain(chain, seed=k, split=k))
        assert arm.link_names[k - 1] == [f"l{k}", f"l{k}_mass"] + (["tool0"] if k == 5 else [])
        _same_dynamics(chain, SerialChain(arm.params))


def test_kinematics_agree_with_the_urdf_parsers_own_forward_kinematics():
    """base @ tool_point(q) is where yourdfpy puts the tool link at the same joint values."""
    import io

    import yourdfpy

    chain = _mixed_chain()
    text = urdf_of_chain(chain, seed=7)
    arm = chain_from_urdf(text)
    back = SerialChain(arm.params)
    urdf = yourdfpy.URDF.load(io.BytesIO(text.encode()), load_meshes=False)
    rng = np.random.default_rng(8)
    for q, _, _ in _random_states(chain.n, rng):
        urdf.update_cfg(dict(zip(arm.joint_names, q)))
        expected = urdf.get_transform("tool0", "base")[:3, 3]
        assert np.allclose((arm.base @ np.append(back.tool_point(q), 1.0))[:3], expected, atol=1e-9)


def test_frame_0_is_up_with_gravity_down_and_on_joint_1s_axis():
    arm = chain_from_urdf(urdf_of_chain(_puma(), seed=5))
    assert arm.params.gravity == (0.0, -9.81, 0.0)
    assert np.allclose(arm.base[:3, 1], (0.0, 0.0, 1.0))      # +Y0 is the URDF's up
    assert arm.params.links[0].a == 0.0
    assert SerialChain(arm.params).task == "position"   # a spatial arm: the tool point's (x, y, z)
    assert any("tool0" in note for note in arm.notes)


_GOOD_LINK = '<link name="{}"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>'


def _robot(body: str) -> str:
    return f'<robot name="r">{body}</robot>'


def _joint(name: str, parent: str, child: str, kind: str = "revolute", extra: str = "") -> str:
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="0 0 1"/>{extra}</joint>')


@pytest.mark.parametrize("text, words", [
    ("not xml at all <", "not well-formed XML"),
    ("<robots/>", "root element must be <robot>"),
    ('<robot name="r"/>', "no <link>"),
    (_robot(_GOOD_LINK.format("a")), "no moving joint"),
    (_robot(_GOOD_LINK.format("a") + _GOOD_LINK.format("b") + _joint("j", "a", "b", "floating")),
     "'floating'"),
    (_robot(_GOOD_LINK.format("a") + _GOOD_LINK.format("b") + _joint("j", "a", "b", "planar")), "'planar'"),
    (_robot("".join(_GOOD_LINK.format(x) for x in "abc") + _joint("j1", "a", "b") + _joint("j2", "a", "c")),
     "not a serial chain: link 'a' carries moving joints on 2 branches"),
    (_robot("".join(_GOOD_LINK.format(x) for x in "abcd") + _joint("j1", "a", "b") + _joint("f", "a", "c", "fixed")
            + _joint("j2", "c", "d")), "not a serial chain"),
    (_robot("".join(_GOOD_LINK.format(x) for x in "abc") + _joint("j1", "a", "b") + _joint("j2", "b", "c")
            + _joint("j3", "c", "b")), "child of two joints"),
    (_robot("".join(_GOOD_LINK.format(x) for x in "ab") + _joint("j1", "a", "b") + _joint("j2", "b", "a")),
     "exactly one root link"),
    (_robot(_GOOD_LINK.format("a") + _joint("j1", "a", "zz")), "'zz', which is not a <link>"),
    (_robot("".join(_GOOD_LINK.format(x) for x in "abc") + _joint("j1", "a", "b")
            + _joint("j2", "b", "c", extra='<mimic joint="j1"/>')), "mimic"),
    (_robot(_GOOD_LINK.format("a") + '<link name="b"><inertial><mass value="1"/>'
            '<inertia ixx="1" iyy="1" izz="5"/></inertial></link>' + _joint("j1", "a", "b")),
     "triangle inequality"),
    (_robot(_GOOD_LINK.format("a") + '<link name="b"><inertial><mass value="-1"/></inertial></link>'
            + _joint("j1", "a", "b")), "mass must be >= 0"),
    (_robot(_GOOD_LINK.format("a") + _GOOD_LINK.format("b") + '<joint name="j" type="revolute"><parent link="a"/>'
            '<child link="b"/><axis xyz="0 0 0"/></joint>'), "zero axis"),
    (_robot(_GOOD_LINK.format("a") + _GOOD_LINK.format("b") + '<joint name="j" type="revolute"><parent link="a"/>'
            '<child link="b"/><origin xyz="nan 0 0"/></joint>'), "not finite"),
    ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>',
     "DOCTYPE and ENTITY"),
    (_robot(_GOOD_LINK.format("a") + '<link name="b"/>' + _joint("j1", "a", "b")),
     "mass matrix is singular: joint 'j1' can move without moving any mass"),
    (_robot(_GOOD_LINK.format("a") + '<link name="b"/>' + _GOOD_LINK.format("c") + _joint("j1", "a", "b")
            + _joint("j2", "b", "c")), "joints 'j1', 'j2' can move"),
    ('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="l" value="0.3"/>'
     '<link name="a"/><joint name="j" type="revolute"><origin xyz="0 0 ${l}"/></joint></robot>', "xacro file"),
    ('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:include filename="arm.xacro"/></robot>',
     "expand it to plain URDF first"),
    (_robot("".join(_GOOD_LINK.format(f"l{i}") for i in range(14))
            + "".join(_joint(f"j{i}", f"l{i}", f"l{i + 1}") for i in range(13))), "at most 12"),
])
def test_bad_or_non_serial_urdfs_get_an_error_that_says_what_is_wrong(text, words):
    with pytest.raises(InputError, match="urdf") as info:
        chain_from_urdf(text)
    assert words in str(info.value)


def test_a_description_too_large_is_refused_before_it_is_parsed():
    with pytest.raises(InputError, match="at most 1000000"):
        chain_from_urdf("<robot>" + " " * 1_000_001 + "</robot>")


# -- the API: POST /api/models/urdf, then the model in a scenario ------------------------------------
@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from test_api_support import client_for, settings_for

    # a 5 s six-joint run: milliseconds compiled, about a minute on the plain loop (before the warm-up is done)
    with client_for(settings_for(tmp_path_factory.mktemp("urdf"), run_time_limit_s=600)) as c:
        yield c


def _warm(client) -> None:
    from test_api_support import wait_until

    warmer = getattr(client.app.state.services, "warmer", None)
    if warmer is not None:  # the compiled loop once the server's warm-up has loaded it
        wait_until(lambda: warmer.state != "warming", timeout=900, what="the fast-path warm-up")


def test_an_uploaded_puma_urdf_tracks_under_computed_torque_through_the_api(client):
    """The PUMA 560 as a URDF, read by the API, simulated with a perfect model: the arm tracks (final error
    below 1e-3 rad, the issue's bound for the built-in PUMA) and the answer draws it in 3-D."""
    r = client.post("/api/models/urdf", json={"urdf": urdf_of_chain(_puma(), seed=11)})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["n"] == 6 and body["name"] == "generated" and body["model"]["name"] == "serial_chain"
    assert body["joint_names"] == [f"j{i}" for i in range(1, 7)]
    assert len(body["base"]) == 4 and len(body["limits"]) == 6
    scenario = {"model": body["model"], "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
                "trajectory": {"type": "sinusoid", "offset": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
                               "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3},
                "duration": 5.0, "servo_rate": 1000}
    _warm(client)
    r = client.post("/api/simulations", json=scenario)
    assert r.status_code == 200, r.text
    run = r.json()
    assert run["status"] == "ok", run["message"]
    assert run["engine"] == "fast" and run["model"]["n"] == 6
    assert np.max(np.abs(np.array(run["error"][-1]))) < 1e-3
    assert run["frames"], "the 3-D view gets frames of the chain"


def test_a_non_serial_urdf_is_a_422_naming_the_field_and_the_reason(client):
    text = _robot("".join(_GOOD_LINK.format(x) for x in "abc") + _joint("j1", "a", "b") + _joint("j2", "a", "c"))
    r = client.post("/api/models/urdf", json={"urdf": text})
    assert r.status_code == 422
    assert r.json()["message"].startswith("body.urdf: not a serial chain: link 'a'")
    r = client.post("/api/models/urdf", json={"urdf": ""})
    assert r.status_code == 422 and "body.urdf" in r.json()["message"]
    r = client.post("/api/models/urdf", json={"text": "<robot/>"})
    assert r.status_code == 422 and "urdf" in r.json()["message"]


def test_what_ros_urdfs_carry_besides_the_arm_is_ignored_and_the_tool_is_the_farthest_end():
    """xacro's namespace, comments, <gazebo>, <transmission>, materials, a 'world' root on a fixed joint,
    mesh visuals that are never opened; of two frames fixed to the last link, the farther is the tool."""
    text = """<?xml version="1.0"?>
<!-- generated by xacro -->
<robot name="wall_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <gazebo><plugin filename="libgazebo_ros_control.so" name="ros_control"/></gazebo>
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base_link"/><origin xyz="1 2 0.5" rpy="0 0 0.7"/></joint>
  <link name="base_link"><visual><geometry><mesh filename="package://wall_arm/meshes/base.stl"/></geometry></visual></link>
  <joint name="hinge" type="continuous"><parent link="base_link"/><child link="arm"/><axis xyz="1 0 0"/>
    <dynamics damping="0.2" friction="0.05"/></joint>
  <link name="arm"><inertial><origin xyz="0 0 -0.3"/><mass value="2"/>
    <inertia ixx="0.06" iyy="0.06" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><cylinder radius="0.02" length="0.6"/></geometry></visual></link>
  <joint name="camera_mount" type="fixed"><parent link="arm"/><child link="camera"/><origin xyz="0 0.05 -0.1"/></joint>
  <link name="camera"/>
  <joint name="tcp_joint" type="fixed"><parent link="arm"/><child link="tcp"/><origin xyz="0 0 -0.6"/></joint>
  <link name="tcp"/>
  <transmission name="t"><type>transmission_interface/SimpleTransmission</type>
    <joint name="hinge"><hardwareInterface>EffortJointInterface</hardwareInterface></joint></transmission>
</robot>"""
    arm = chain_from_urdf(text)
    assert arm.name == "wall_arm" and arm.joint_names == ["hinge"]
    assert arm.limits == [{"lower": None, "upper": None, "velocity": None, "effort": None}]
    assert "tool point: the origin of link 'tcp'" in arm.notes
    chain = SerialChain(arm.params)
    assert np.isclose(np.linalg.norm(chain.tool_point([0.0])), 0.6)
    # a pendulum of 2 kg, centre 0.3 m below a horizontal hinge: G = m g l sin(q), M = I_xx + m l^2
    for q in (0.0, 0.4, -1.1):
        assert np.isclose(chain.gravity([q])[0], 2 * 9.81 * 0.3 * math.sin(q), rtol=1e-12, atol=1e-12)
        assert np.isclose(chain.mass_matrix([q])[0, 0], 0.06 + 2 * 0.3 ** 2, rtol=1e-12)
    assert chain.smooth_friction([0.0], [2.0])[0] == pytest.approx(0.4) and chain.coulomb_level()[0] == 0.05


def test_the_urdf_may_come_as_a_file_upload_or_as_the_body_itself(client):
    """As a script or a form would send it: multipart field ``file`` (curl -F file=@arm.urdf), or the XML as the
    body; the same answer as the JSON form. Other bodies get a 422 naming what was expected."""
    text = urdf_of_chain(_mixed_chain(), seed=2)
    want = client.post("/api/models/urdf", json={"urdf": text}).json()
    r = client.post("/api/models/urdf", files={"file": ("arm.urdf", text.encode(), "application/xml")})
    assert r.status_code == 200, r.text
    assert r.json() == want
    r = client.post("/api/models/urdf", content=text.encode(), headers={"content-type": "application/xml"})
    assert r.status_code == 200, r.text
    assert r.json() == want
    r = client.post("/api/models/urdf", files={"other": ("arm.urdf", text.encode(), "application/xml")})
    assert r.status_code == 422 and r.json()["message"] == "body.file: expected a file in the multipart field 'file'"
    r = client.post("/api/models/urdf", content=b"\xff\xfe<robot", headers={"content-type": "application/xml"})
    assert r.status_code == 422 and "UTF-8" in r.json()["message"]
    r = client.post("/api/models/urdf", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["message"].startswith("body")


def test_a_planar_arm_from_a_urdf_takes_the_books_cartesian_laws():
    """A planar URDF arm gets the book's task (x, y, phi), so Cartesian decoupling (Fig. 10.14) runs on it with a
    square Jacobian and tracks as on the closed-form arm (final task error below 1e-4 with a perfect model)."""
    from app.sim.scenario import Scenario, run_scenario

    arm = chain_from_urdf(urdf_of_chain(three_link_chain(dict(g=9.81)), seed=9))
    doc = {"model": {"name": "serial_chain", "params": arm.params.model_dump(mode="json")},
           "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
           "trajectory": {"type": "sinusoid", "offset": [0.3, 1.0, -0.6], "amplitude": [0.3, 0.2, 0.2],
                          "frequency": 0.5},
           "duration": 2.0, "servo_rate": 1000}
    result = run_scenario(Scenario.model_validate(doc))
    assert result.status == "ok", result.message
    assert result.signals["task_error"].shape[1] == 3
    assert np.abs(result.signals["task_error"][-1]).max() < 1e-4


_SHAPES_URDF = """<robot name="shapes">
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
  <link name="base_link">
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.08" length="0.1"/></geometry>
      <material name="steel"/></visual>
    <visual><geometry><mesh filename="package://arm/base.stl"/></geometry></visual></link>
  <link name="upper"><inertial><origin xyz="0.15 0 0"/><mass value="1"/><inertia ixx="0.001" iyy="0.01" izz="0.01"/></inertial>
    <visual><origin xyz="0.15 0 0" rpy="0.2 -0.4 0.9"/><geometry><box size="0.3 0.04 0.05"/></geometry>
      <material name="blue"><color rgba="0.1 0.3 0.8 0.9"/></material></visual></link>
  <link name="fore"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.004" izz="0.004"/></inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.02" length="0.2"/></geometry></visual></link>
  <link name="tip"><visual><geometry><sphere radius="0.03"/></geometry></visual></link>
  <joint name="yaw" type="revolute"><parent link="base_link"/><child link="upper"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/></joint>
  <joint name="pitch" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0.3 0 0" rpy="0.3 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="fore"/><child link="tip"/><origin xyz="0.2 0 0"/></joint>
</robot>"""


def test_the_urdfs_boxes_cylinders_and_spheres_move_with_their_links_in_the_3d_view():
    """Each primitive visual becomes a VisualShape of its body's DH frame (the base's: frame 0); drawn by the 3-D
    view it sits where yourdfpy's forward kinematics puts it, at every configuration; meshes are counted in a note."""
    import io

    import yourdfpy

    from app.viz.scene import Drawing, _matrix, drawing_for, scene_commands

    arm = chain_from_urdf(_SHAPES_URDF)
    shapes = arm.params.visuals
    assert [(v.link, v.shape) for v in shapes] == [(0, "cylinder"), (1, "box"), (2, "cylinder"), (2, "sphere")]
    assert shapes[0].color == (0.6, 0.6, 0.65, 1.0) and shapes[1].color == (0.1, 0.3, 0.8, 0.9)
    assert any("1 mesh visual is not drawn" in n for n in arm.notes)
    chain = SerialChain(arm.params)
    drawing = drawing_for(chain)
    urdf = yourdfpy.URDF.load(io.BytesIO(_SHAPES_URDF.encode()), load_meshes=False)
    owners = ["base_link", "upper", "fore", "tip"]
    visual_origins = [urdf.link_map[name].visuals[0].origin for name in owners]
    visual_origins = [np.eye(4) if T is None else T for T in visual_origins]
    rng = np.random.default_rng(3)
    for q in [np.zeros(2)] + [rng.uniform(-2, 2, 2) for _ in range(4)]:
        urdf.update_cfg(dict(zip(arm.joint_names, q)))
        bodies = drawing.bodies(q)
        for k, (name, origin) in enumerate(zip(owners, visual_origins)):
            expected = urdf.get_transform(name, "base_link") @ origin
            pose = bodies[f"shape{k}"]
            got = arm.base @ _matrix(pose.position, pose.quaternion)
            assert np.allclose(got, expected, atol=1e-9), (k, q)
    kinds = {c["object"]["geometries"][0]["type"] for c in scene_commands(chain) if c.get("type") == "set_object"
             and "/shape" in c["path"]}
    assert kinds == {"BoxGeometry", "CylinderGeometry", "SphereGeometry"}


def test_a_visual_shape_must_have_a_size_and_a_frame():
    with pytest.raises(ValueError, match="size: a box needs 3 positive"):
        SerialChain({"links": [{"mass": 1.0}], "visuals": [{"link": 1, "shape": "box", "size": [0.1, 0.0, 0.1]}]})
    with pytest.raises(ValueError, match=r"visuals\[0\].link: 2 names no frame"):
        SerialChain({"links": [{"mass": 1.0}], "visuals": [{"link": 2, "shape": "sphere", "size": [0.1, 0.0, 0.0]}]})
