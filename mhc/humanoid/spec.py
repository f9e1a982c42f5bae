"""The one body spec of the mhc humanoid (AMP/DeepMimic dimensions), z-up, metres, kilograms.

Everything else -- both URDF models, FK, the motion layout, masses and inertias -- is derived from the tables
in this file. Link frames sit at the joints; a body's offset is its joint's position in the parent's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head",
    "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_arm", "left_lower_arm", "left_hand",
    "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
)  # fmt: skip
PARENTS: tuple[int, ...] = (-1, 0, 1, 1, 3, 4, 1, 6, 7, 0, 9, 10, 0, 12, 13)
OFFSETS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.236151),
    (0.0, 0.0, 0.223894),
    (-0.02405, -0.18311, 0.2435),
    (0.0, 0.0, -0.274788),
    (0.0, 0.0, -0.258947),
    (-0.02405, 0.18311, 0.2435),
    (0.0, 0.0, -0.274788),
    (0.0, 0.0, -0.258947),
    (0.0, -0.084887, 0.0),
    (0.0, 0.0, -0.421546),
    (0.0, 0.0, -0.40987),
    (0.0, 0.084887, 0.0),
    (0.0, 0.0, -0.421546),
    (0.0, 0.0, -0.40987),
)
NUM_BODIES = len(BODY_NAMES)


@dataclass(frozen=True)
class Joint:
    """The joint that attaches `body` to its parent.

    kind is "ball" (3 DoF, the URDF's x,y,z revolute triple), "hinge" (1 DoF about +y) or "fixed".
    lower/upper are per-axis limits in radians (x, y, z for a ball joint). kp/kd are the PD gains
    (N·m/rad, N·m·s/rad) and effort the torque limit (N·m), all per DoF.
    """

    name: str
    body: str
    kind: str
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    kp: float
    kd: float
    effort: float

    @property
    def num_dofs(self) -> int:
        """DoF count: 3 for a ball joint, 1 for a hinge, 0 for a fixed joint."""
        return {"ball": 3, "hinge": 1, "fixed": 0}[self.kind]


def _deg(*values: float) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


# Limits follow the AMP humanoid's per-axis ranges; gains are AMP's (= DeepMimic's) and efforts DeepMimic's
# torque limits (pybullet_envs deep_mimic humanoid_stable_pd).
JOINTS: tuple[Joint, ...] = (
    Joint("abdomen", "torso", "ball", _deg(-60, -60, -50), _deg(60, 90, 50), 1000.0, 100.0, 200.0),
    Joint("neck", "head", "ball", _deg(-50, -40, -45), _deg(50, 60, 45), 100.0, 10.0, 50.0),
    Joint("right_shoulder", "right_upper_arm", "ball", _deg(-180, -180, -90), _deg(45, 60, 90), 400.0, 40.0, 100.0),
    Joint("right_elbow", "right_lower_arm", "hinge", _deg(-160), _deg(0), 300.0, 30.0, 60.0),
    Joint("right_wrist", "right_hand", "fixed", (), (), 0.0, 0.0, 0.0),
    Joint("left_shoulder", "left_upper_arm", "ball", _deg(-45, -180, -90), _deg(180, 60, 90), 400.0, 40.0, 100.0),
    Joint("left_elbow", "left_lower_arm", "hinge", _deg(-160), _deg(0), 300.0, 30.0, 60.0),
    Joint("left_wrist", "left_hand", "fixed", (), (), 0.0, 0.0, 0.0),
    Joint("right_hip", "right_thigh", "ball", _deg(-60, -140, -60), _deg(15, 60, 35), 500.0, 50.0, 200.0),
    Joint("right_knee", "right_shin", "hinge", _deg(0), _deg(160), 500.0, 50.0, 150.0),
    Joint("right_ankle", "right_foot", "ball", _deg(-30, -55, -40), _deg(30, 55, 40), 400.0, 40.0, 90.0),
    Joint("left_hip", "left_thigh", "ball", _deg(-15, -140, -35), _deg(60, 60, 60), 500.0, 50.0, 200.0),
    Joint("left_knee", "left_shin", "hinge", _deg(0), _deg(160), 500.0, 50.0, 150.0),
    Joint("left_ankle", "left_foot", "ball", _deg(-30, -55, -40), _deg(30, 55, 40), 400.0, 40.0, 90.0),
)
HINGE_AXIS = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Geom:
    """One collision shape of a body, in the body's frame.

    kind "sphere": a=centre, radius. kind "capsule": segment a→b, radius. kind "box": a=centre, half=half extents
    (axis-aligned in the body frame). density in kg/m³.
    """

    body: str
    kind: str
    a: tuple[float, float, float]
    radius: float = 0.0
    b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    half: tuple[float, float, float] = (0.0, 0.0, 0.0)
    density: float = 1000.0


# Shapes and densities of the AMP humanoid (densities ~1000-2200 kg/m³, i.e. human-like tissue and bone mixes).
GEOMS: tuple[Geom, ...] = (
    Geom("pelvis", "sphere", (0.0, 0.0, 0.07), 0.09, density=2226.0),
    Geom("pelvis", "sphere", (0.0, 0.0, 0.205), 0.07, density=2226.0),
    Geom("torso", "sphere", (0.0, 0.0, 0.12), 0.11, density=1794.0),
    Geom("torso", "capsule", (-0.0060125, -0.0457775, 0.2287955), 0.045, (-0.016835, -0.128177, 0.2376182), density=1100.0),
    Geom("torso", "capsule", (-0.0060125, 0.0457775, 0.2287955), 0.045, (-0.016835, 0.128177, 0.2376182), density=1100.0),
    Geom("head", "sphere", (0.0, 0.0, 0.175), 0.095, density=1081.0),
    Geom("right_upper_arm", "capsule", (0.0, 0.0, -0.05), 0.045, (0.0, 0.0, -0.23), density=982.0),
    Geom("right_lower_arm", "capsule", (0.0, 0.0, -0.0525), 0.04, (0.0, 0.0, -0.1875), density=1056.0),
    Geom("right_hand", "sphere", (0.0, 0.0, 0.0), 0.04, density=1865.0),
    Geom("left_upper_arm", "capsule", (0.0, 0.0, -0.05), 0.045, (0.0, 0.0, -0.23), density=982.0),
    Geom("left_lower_arm", "capsule", (0.0, 0.0, -0.0525), 0.04, (0.0, 0.0, -0.1875), density=1056.0),
    Geom("left_hand", "sphere", (0.0, 0.0, 0.0), 0.04, density=1865.0),
    Geom("right_thigh", "capsule", (0.0, 0.0, -0.06), 0.055, (0.0, 0.0, -0.36), density=1269.0),
    Geom("right_shin", "capsule", (0.0, 0.0, -0.045), 0.05, (0.0, 0.0, -0.355), density=1014.0),
    Geom("right_foot", "box", (0.045, 0.0, -0.0225), half=(0.0885, 0.045, 0.0275), density=1141.0),
    Geom("left_thigh", "capsule", (0.0, 0.0, -0.06), 0.055, (0.0, 0.0, -0.36), density=1269.0),
    Geom("left_shin", "capsule", (0.0, 0.0, -0.045), 0.05, (0.0, 0.0, -0.355), density=1014.0),
    Geom("left_foot", "box", (0.045, 0.0, -0.0225), half=(0.0885, 0.045, 0.0275), density=1141.0),
)  # fmt: skip


def body_index(name: str) -> int:
    """Index of a body by name; the error lists the valid names."""
    if name not in BODY_NAMES:
        raise ValueError(f"unknown body {name!r}; valid bodies: {', '.join(BODY_NAMES)}")
    return BODY_NAMES.index(name)


def joint_of_body(body: str) -> Joint:
    """The joint attaching `body` to its parent (the pelvis has none)."""
    for joint in JOINTS:
        if joint.body == body:
            return joint
    raise ValueError(f"body {body!r} has no parent joint")


def actuated_joints() -> tuple[Joint, ...]:
    """Joints with DoF, in DoF order (the order of the 28-vector)."""
    return tuple(j for j in JOINTS if j.num_dofs > 0)


def dof_names() -> tuple[str, ...]:
    """Names of the 28 DoF: ``<joint>_x/_y/_z`` for ball joints, ``<joint>`` for hinges."""
    names: list[str] = []
    for j in actuated_joints():
        names += [f"{j.name}_{ax}" for ax in "xyz"] if j.kind == "ball" else [j.name]
    return tuple(names)


NUM_DOFS = sum(j.num_dofs for j in JOINTS)


@dataclass(frozen=True)
class MassProperties:
    """Mass (kg), centre of mass (m, body frame) and inertia tensor (kg·m², about the COM, body axes)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def _solid_inertia(geom: Geom) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM and inertia about the COM (in body axes) of one solid shape."""
    a = np.asarray(geom.a, dtype=np.float64)
    if geom.kind == "sphere":
        m = geom.density * 4.0 / 3.0 * math.pi * geom.radius**3
        return m, a, np.eye(3) * 0.4 * m * geom.radius**2
    if geom.kind == "box":
        h = np.asarray(geom.half) * 2.0
        m = geom.density * float(np.prod(h))
        return m, a, np.diag([h[1] ** 2 + h[2] ** 2, h[0] ** 2 + h[2] ** 2, h[0] ** 2 + h[1] ** 2]) * m / 12.0
    return _capsule_inertia(geom)


def _capsule_inertia(geom: Geom) -> tuple[float, np.ndarray, np.ndarray]:
    a, b, r = np.asarray(geom.a), np.asarray(geom.b), geom.radius
    axis = b - a
    length = float(np.linalg.norm(axis))
    m_cyl = geom.density * math.pi * r**2 * length
    m_hemi = geom.density * 2.0 / 3.0 * math.pi * r**3  # each end cap
    m = m_cyl + 2.0 * m_hemi
    # Inertia about the capsule axis (a) and about a perpendicular axis through the centre (p).
    i_a = m_cyl * r**2 / 2.0 + 2.0 * m_hemi * 2.0 * r**2 / 5.0
    cap_offset = length / 2.0 + 3.0 * r / 8.0  # hemisphere COM distance from the capsule centre
    i_hemi_own = (83.0 / 320.0) * m_hemi * r**2
    i_p = m_cyl * (3.0 * r**2 + length**2) / 12.0 + 2.0 * (i_hemi_own + m_hemi * cap_offset**2)
    u = axis / length
    inertia = i_p * np.eye(3) + (i_a - i_p) * np.outer(u, u)
    return m, (a + b) / 2.0, inertia


def mass_properties(body: str) -> MassProperties:
    """Mass properties of a body from its collision geometry and densities (parallel-axis sum)."""
    parts = [_solid_inertia(g) for g in GEOMS if g.body == body]
    if not parts:
        raise ValueError(f"body {body!r} has no geometry")
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i_c in parts:
        d = c - com
        inertia += i_c + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return MassProperties(mass, com, inertia)


def total_mass() -> float:
    """Mass of the whole humanoid (kg)."""
    return sum(mass_properties(b).mass for b in BODY_NAMES)
