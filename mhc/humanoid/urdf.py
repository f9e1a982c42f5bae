"""Write the two models of the one body spec.

- `build_kinematic_urdf`: standard URDF (yourdfpy, pytorch-kinematics): each ball joint is three revolute joints
  x, y, z with two tiny intermediate links; shapes are only sphere, cylinder and box (capsule = cylinder + 2 spheres).
- `build_sim_urdf`: the PyBullet simulation model: spherical joints and native capsules (PyBullet's URDF extension).

Both carry the same link frames (at the joints) and masses, so FK agrees exactly. The simulation model's
inertias can be scaled (`inertia_scale`): a stand-in for the rotor inertia (armature) PyBullet lacks, without
which stable PD plus ground contact diverges at every rate we measured (docs/architecture.md, "Physics").
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np

from mhc.humanoid import spec

_TINY_MASS = 1e-4
_TINY_INERTIA = 1e-7


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _rpy_aligning_z(direction: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a frame whose z axis is `direction`."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    m = np.stack([x, np.cross(z, x), z], axis=1)
    pitch = math.asin(-max(-1.0, min(1.0, m[2, 0])))
    return math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])


def _shape(tag: str, xyz, rpy, geometry: str) -> str:
    return f'    <{tag}><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><geometry>{geometry}</geometry></{tag}>\n'


def _geom_xml(g: spec.Geom, native_capsule: bool) -> str:
    """Collision and visual elements of one shape."""
    parts: list[tuple[tuple, tuple, str]] = []
    if g.kind == "sphere":
        parts.append((g.a, (0, 0, 0), f'<sphere radius="{g.radius:.9g}"/>'))
    elif g.kind == "box":
        parts.append((g.a, (0, 0, 0), f'<box size="{_fmt(np.asarray(g.half) * 2)}"/>'))
    else:
        a, b = np.asarray(g.a), np.asarray(g.b)
        length = float(np.linalg.norm(b - a))
        rpy = _rpy_aligning_z(b - a)
        centre = tuple((a + b) / 2)
        if native_capsule:
            parts.append((centre, rpy, f'<capsule radius="{g.radius:.9g}" length="{length:.9g}"/>'))
        else:
            parts.append((centre, rpy, f'<cylinder radius="{g.radius:.9g}" length="{length:.9g}"/>'))
            parts += [(tuple(p), (0, 0, 0), f'<sphere radius="{g.radius:.9g}"/>') for p in (a, b)]
    xml = ""
    for xyz, rpy, geometry in parts:
        for tag in ("collision", "visual"):
            xml += _shape(tag, xyz, rpy, geometry)
    return xml


def _inertial_xml(mass: float, com, inertia: np.ndarray) -> str:
    i = inertia
    return (
        f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
        f'<inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" iyy="{i[1, 1]:.9g}" '
        f'iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/></inertial>\n'
    )


def _body_link(body: str, sim: bool, inertia_scale: float = 1.0) -> str:
    props = spec.mass_properties(body)
    shapes = [g for g in spec.GEOMS if g.body == body]
    inertia = props.inertia * inertia_scale
    if sim:
        # PyBullet rotates a non-diagonal inertial frame onto its principal axes and then applies the spherical
        # joint's state in that rotated frame (measured: the torso's children off by up to 9.6 cm). Only the
        # torso has off-diagonal terms (0.0022 of 0.07-0.09 kg·m²), so the sim model drops them.
        inertia = np.diag(np.diag(inertia))
    xml = f'  <link name="{body}">\n' + _inertial_xml(props.mass, props.com, inertia)
    for g in shapes:
        xml += _geom_xml(g, native_capsule=sim)
    return xml + "  </link>\n"


def _tiny_link(name: str) -> str:
    return f'  <link name="{name}">\n' + _inertial_xml(_TINY_MASS, (0, 0, 0), np.eye(3) * _TINY_INERTIA) + "  </link>\n"


def _joint_xml(name, kind, parent, child, xyz, axis=None, limit=None) -> str:
    xml = f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/><child link="{child}"/>\n'
    xml += f'    <origin xyz="{_fmt(xyz)}" rpy="0 0 0"/>\n'
    if axis is not None:
        xml += f'    <axis xyz="{_fmt(axis)}"/>\n'
    if limit is not None:
        lower, upper, effort = limit
        xml += f'    <limit lower="{lower:.9g}" upper="{upper:.9g}" effort="{effort:.9g}" velocity="100"/>\n'
    return xml + "  </joint>\n"


def _joints_kinematic(joint: spec.Joint, parent: str, offset) -> str:
    if joint.kind == "fixed":
        return _joint_xml(joint.name, "fixed", parent, joint.body, offset)
    if joint.kind == "hinge":
        limit = (joint.lower[0], joint.upper[0], joint.effort)
        return _joint_xml(joint.name, "revolute", parent, joint.body, offset, spec.HINGE_AXIS, limit)
    xml, links, prev = "", [f"{joint.body}_x", f"{joint.body}_y", joint.body], parent
    for k, (axis_name, child) in enumerate(zip("xyz", links)):
        if child != joint.body:
            xml += _tiny_link(child)
        axis = np.eye(3)[k]
        limit = (joint.lower[k], joint.upper[k], joint.effort)
        xml += _joint_xml(
            f"{joint.name}_{axis_name}", "revolute", prev, child, offset if k == 0 else (0, 0, 0), axis, limit
        )
        prev = child
    return xml


def _joints_sim(joint: spec.Joint, parent: str, offset) -> str:
    if joint.kind == "fixed":
        return _joint_xml(joint.name, "fixed", parent, joint.body, offset)
    if joint.kind == "hinge":
        limit = (joint.lower[0], joint.upper[0], joint.effort)
        return _joint_xml(joint.name, "revolute", parent, joint.body, offset, spec.HINGE_AXIS, limit)
    # The axis means nothing for a spherical joint; it only keeps PyBullet's URDF parser from warning.
    return _joint_xml(joint.name, "spherical", parent, joint.body, offset, axis=(1, 0, 0))


def _build(sim: bool, inertia_scale: float = 1.0) -> str:
    name = "mhc_humanoid_sim" if sim else "mhc_humanoid"
    xml = f'<?xml version="1.0"?>\n<!-- generated by mhc.humanoid.urdf from mhc/humanoid/spec.py -->\n<robot name="{name}">\n'
    xml += _body_link(spec.BODY_NAMES[0], sim, inertia_scale)
    for j in range(1, spec.NUM_BODIES):
        body, parent = spec.BODY_NAMES[j], spec.BODY_NAMES[spec.PARENTS[j]]
        joint = spec.joint_of_body(body)
        xml += _body_link(body, sim, inertia_scale)
        xml += (_joints_sim if sim else _joints_kinematic)(joint, parent, spec.OFFSETS[j])
    return xml + "</robot>\n"


def build_kinematic_urdf() -> str:
    """Standard URDF text of the kinematic model (revolute triples, no capsules)."""
    return _build(sim=False)


def build_sim_urdf(inertia_scale: float = 1.0) -> str:
    """PyBullet URDF text of the simulation model (spherical joints, capsules), inertias × inertia_scale."""
    return _build(sim=True, inertia_scale=inertia_scale)


def cache_dir() -> Path:
    """Root of mhc's cache: $MHC_CACHE, else ~/.cache/mhc."""
    return Path(os.environ.get("MHC_CACHE", Path.home() / ".cache" / "mhc"))


def _write_cached(text: str, stem: str) -> Path:
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = cache_dir() / "models" / f"{stem}_{digest}.urdf"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def kinematic_urdf_path() -> Path:
    """Path of the kinematic URDF, written to the cache on first use (named by its content hash)."""
    return _write_cached(build_kinematic_urdf(), "mhc_humanoid")


def sim_urdf_path(inertia_scale: float = 1.0) -> Path:
    """Path of the PyBullet simulation URDF (inertias × inertia_scale), written to the cache on first use."""
    return _write_cached(build_sim_urdf(inertia_scale), "mhc_humanoid_sim")
