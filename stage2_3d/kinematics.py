"""Kinematics of the KUKA LBR iiwa, read from PyBullet's URDF (``kuka_iiwa/model.urdf``).

Nothing about the arm's geometry is typed in by hand: joint limits, the
shoulder point, the reach, the smallest reach and the link thickness are all
measured on the URDF as PyBullet loads it.

Points and frames (PyBullet link ``j`` is the child of joint ``j``, 0-based):

* the **end-effector point** is the origin of link 6's frame (the flange, URDF
  ``lbr_iiwa_link_7``): ``getLinkState(arm, 6)[4]``;
* the **shoulder** is the origin of link 1's frame (joint 2). It lies on joint
  1's axis, so no joint moves it: it is the fixed centre the arm reaches around;
* **link points** are the base origin followed by the frame origins of links
  0..6, i.e. every joint position and, last, the end effector. On this arm all
  of them lie on the links' centre lines.

Reach. Consecutive frame origins are fixed on one rigid link, so their distance
``l_j = |p_{j+1} - p_j|`` does not depend on ``q``, and by the triangle inequality

    |p_ee - p_shoulder| <= sum_j l_j   (sum from the shoulder to the end effector)

with equality for the straight pose ``q = 0``. That sum (0.901 m for this URDF:
0.42 + 0.40 + 0.081) is the arm's reach, measured from the shoulder.

Jacobian point. ``calculateJacobian``'s ``localPosition`` is taken in the
link's own frame (the URDF frame; PyBullet's docs say "around its center of
mass", but finite differences show otherwise), so ``(0, 0, 0)`` gives the
Jacobian of the link-6 frame origin, our end-effector point. ``getLinkState``'s
velocity, by contrast, is that of the link's centre of mass, 0.02 m further
along link 6's z axis (``localInertialFramePosition``): the world computes the
end-effector velocity as ``J(q) qdot`` instead (``tests/test_stage2_world.py``
checks all three against each other).

Capsules. For whole-arm distances every link is also modelled as one capsule
(a segment thickened by a radius) fixed in the link's frame: the
minimum-volume capsule that encloses the link's collision mesh
(:func:`link_capsules`). Enclosing makes its distance to an obstacle a lower
bound of PyBullet's; minimum volume keeps that bound tight
(``tests/test_link_geometry.py`` measures how tight).
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pybullet as pb
import pybullet_data

URDF = "kuka_iiwa/model.urdf"
#: PyBullet link index whose frame origin is the end-effector point
EE_LINK = 6
N_JOINTS = 7
JOINTS = list(range(N_JOINTS))
#: ``calculateJacobian`` localPosition of the end-effector point: link 6's frame origin (docstring)
JACOBIAN_POINT = (0.0, 0.0, 0.0)
#: default start pose: shoulder leaning forward, elbow bent ~86 deg, end effector at (0.61, 0, 0.49)
HOME = (0.0, 0.5, 0.0, -1.5, 0.0, 0.6, 0.0)
#: height (m) of the floor: the top face of pybullet_data's ``plane.urdf``
FLOOR = 0.0


def connect(mode: int = pb.DIRECT) -> int:
    """A new PyBullet physics client that can find ``pybullet_data`` files."""
    client = pb.connect(mode)
    if client < 0:
        raise RuntimeError(f"PyBullet could not open a physics client (mode {mode})")
    pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    return client


def load_arm(client: int) -> int:
    """Load the KUKA with its base link frame fixed at the world origin."""
    return pb.loadURDF(URDF, basePosition=(0.0, 0.0, 0.0), useFixedBase=True, physicsClientId=client)


def read_joint_limits(arm: int, client: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint limits (rad) of the 7 revolute joints, from ``getJointInfo``."""
    info = [pb.getJointInfo(arm, j, physicsClientId=client) for j in JOINTS]
    return np.array([i[8] for i in info]), np.array([i[9] for i in info])


class KukaModel:
    """The arm alone in a private DIRECT client: forward kinematics and Jacobian for any ``q``.

    Used where no world exists (scenario generation and validation, tests).
    The joint state of this private arm is overwritten by every call.
    """

    def __init__(self):
        self.client = connect()
        self.arm = load_arm(self.client)
        self.pid = os.getpid()
        self.joint_low, self.joint_high = read_joint_limits(self.arm, self.client)
        self._meshes: list[np.ndarray] | None = None

    def _set(self, q) -> None:
        for j, angle in enumerate(np.asarray(q, dtype=float).tolist()):
            pb.resetJointState(self.arm, j, angle, 0.0, physicsClientId=self.client)

    def link_points(self, q) -> np.ndarray:
        """Base origin, the 7 joint positions and (last) the end effector: ``(8, 3)``."""
        self._set(q)
        states = pb.getLinkStates(self.arm, JOINTS, computeForwardKinematics=True,
                                  physicsClientId=self.client)
        return np.array([(0.0, 0.0, 0.0)] + [s[4] for s in states])

    def jacobian(self, q) -> np.ndarray:
        """The 3x7 linear Jacobian of the end-effector point (link 6's frame origin)."""
        q = np.asarray(q, dtype=float).tolist()
        self._set(q)
        zeros = [0.0] * N_JOINTS
        linear, _ = pb.calculateJacobian(self.arm, EE_LINK, JACOBIAN_POINT, q, zeros, zeros,
                                         physicsClientId=self.client)
        return np.array(linear)

    def link_hull_points(self, q) -> list[np.ndarray]:
        """World-frame vertices of each link's collision mesh (base first), at pose ``q``."""
        self._set(q)
        if self._meshes is None:  # the vertices in each link's frame do not change: read them once
            self._meshes = [np.asarray(pb.getMeshData(self.arm, link, physicsClientId=self.client)[1])
                            for link in range(-1, N_JOINTS)]
        out = []
        for link, vertices in zip(range(-1, N_JOINTS), self._meshes):
            if link == -1:
                com_pos, com_orn = pb.getBasePositionAndOrientation(self.arm, physicsClientId=self.client)
            else:
                state = pb.getLinkState(self.arm, link, computeForwardKinematics=True,
                                        physicsClientId=self.client)
                com_pos, com_orn = state[0], state[1]
            # getMeshData gives the vertices in the link's centre-of-mass frame (checked against getAABB)
            rot = np.array(pb.getMatrixFromQuaternion(com_orn)).reshape(3, 3)
            out.append(np.asarray(vertices) @ rot.T + np.asarray(com_pos))
        return out


_MODEL: KukaModel | None = None


def model() -> KukaModel:
    """The process-wide :class:`KukaModel`, created on first use (and again in a forked child)."""
    global _MODEL
    if _MODEL is None or _MODEL.pid != os.getpid():
        _MODEL = KukaModel()
    return _MODEL


def link_points(q) -> np.ndarray:
    """Forward kinematics ``q -> (8, 3)`` points: base, joints 1..7, end effector last."""
    return model().link_points(q)


def forward_kinematics(q) -> np.ndarray:
    """End-effector position (m), shape ``(3,)``."""
    return link_points(q)[-1]


def jacobian(q) -> np.ndarray:
    """The 3x7 linear Jacobian ``d p_ee / d q`` (PyBullet ``calculateJacobian`` at the link-6 origin)."""
    return model().jacobian(q)


def shoulder_and_reach() -> tuple[np.ndarray, float]:
    """The fixed shoulder point and the reach measured from it (module docstring).

    The shoulder is found, not assumed: the last link point that no joint moves
    (checked on a few arbitrary poses). Reach is the sum of the rigid distances
    between consecutive link points from there to the end effector.
    """
    m = model()
    rng = np.random.default_rng(0)
    straight = m.link_points(np.zeros(N_JOINTS))
    fixed = np.ones(len(straight), dtype=bool)
    for _ in range(3):
        q = rng.uniform(0.5 * m.joint_low, 0.5 * m.joint_high)
        fixed &= np.linalg.norm(m.link_points(q) - straight, axis=1) < 1e-6
    k = int(np.flatnonzero(fixed).max())
    reach = float(np.linalg.norm(np.diff(straight[k:], axis=0), axis=1).sum())
    return straight[k], reach


def min_reach() -> float:
    """A lower bound (m) of the end effector's distance from the shoulder: closer goals are unreachable.

    The iiwa is a spherical shoulder (link point 2), an elbow (joint 4, point
    4) and a spherical wrist (joint 6, point 6) with the flange 0.081 m beyond.
    Joint 4's limit ``theta`` stops the elbow from folding further than an
    interior angle of ``pi - theta``, so by the law of cosines the wrist stays at
    least ``sqrt(a^2 + b^2 - 2ab cos(pi - theta))`` from the shoulder (a, b the
    upper arm and forearm), and the end effector at least the flange length
    less than that: 0.329 m (sampled FK finds 0.332).
    """
    m = model()
    p = m.link_points(np.zeros(N_JOINTS))
    upper = float(np.linalg.norm(p[4] - p[2]))
    fore = float(np.linalg.norm(p[6] - p[4]))
    hand = float(np.linalg.norm(p[7] - p[6]))
    theta = float(min(-m.joint_low[3], m.joint_high[3]))
    wrist = float(np.sqrt(upper**2 + fore**2 - 2.0 * upper * fore * np.cos(np.pi - theta)))
    return wrist - hand


def link_radii() -> list[float]:
    """For each link (base first, the hand last), how far its collision mesh reaches out from its
    centre-line segment (m).

    Each link's vertices are measured against its own centre-line segment (the
    link points it carries), which moves rigidly with it.
    """
    m = model()
    q = np.zeros(N_JOINTS)
    points = m.link_points(q)
    # link -1 (base) carries points 0..1, link j carries j+1..j+2; link 6 carries the EE only
    radii = []
    for i, vertices in enumerate(m.link_hull_points(q)):
        a = points[i]
        b = points[min(i + 1, len(points) - 1)]
        ab = b - a
        t = np.clip(((vertices - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
        radii.append(float(np.linalg.norm(vertices - a - t[:, None] * ab, axis=1).max()))
    return radii


@functools.lru_cache(maxsize=1)
def link_capsules() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The minimum-volume capsule enclosing each link's collision mesh, in that link's own frame.

    Returns end points ``a``, ``b`` ``(8, 3)`` (m) and radii ``(8,)``, base
    first (PyBullet link -1, the base frame), then links 0..6 (each link's
    URDF frame, the one ``getLinkState(...)[4:6]`` reports). The fit runs once
    per process (about 0.3 s) on the meshes PyBullet loaded
    (:func:`_min_volume_capsule`).
    """
    m = model()
    q = np.zeros(N_JOINTS)
    hulls = m.link_hull_points(q)
    states = pb.getLinkStates(m.arm, JOINTS, computeForwardKinematics=True, physicsClientId=m.client)
    frames = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))] + [(s[4], s[5]) for s in states]
    a, b, radii = [], [], []
    for vertices, (origin, orientation) in zip(hulls, frames):
        rot = np.array(pb.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        local = np.unique(np.round((vertices - np.asarray(origin)) @ rot, 9), axis=0)  # R^T (v - o), row-wise
        end_a, end_b, radius = _min_volume_capsule(local)
        a.append(end_a)
        b.append(end_b)
        radii.append(radius)
    return np.array(a), np.array(b), np.array(radii)


def _enclosing_capsule(points: np.ndarray, axis: np.ndarray, centre: np.ndarray):
    """The smallest capsule around ``points`` whose axis is the line through ``centre`` along unit ``axis``.

    Its radius is the largest distance ``rho_v`` of a point from the line; a
    point at axial position ``s_v`` is inside if the segment ``[s_a, s_b]``
    comes within ``h_v = sqrt(r^2 - rho_v^2)`` of it, so
    ``s_a = min(s_v + h_v)`` and ``s_b = max(s_v - h_v)``.
    """
    s = (points - centre) @ axis
    rho = np.linalg.norm(points - centre - s[:, None] * axis, axis=1)
    radius = rho.max()
    h = np.sqrt(np.maximum(radius * radius - rho * rho, 0.0))
    s_a, s_b = (s + h).min(), (s - h).max()
    if s_a > s_b:  # every point fits in the ball of radius r: a sphere
        s_a = s_b = 0.5 * (s_a + s_b)
    return centre + s_a * axis, centre + s_b * axis, float(radius)


def _min_volume_capsule(points: np.ndarray):
    """End points and radius of the enclosing capsule of least volume ``pi r^2 L + 4/3 pi r^3``.

    Starts from the points' principal axis through their mean and lets
    Nelder-Mead tilt the axis and shift the line (4 parameters); the radius
    and end points follow from :func:`_enclosing_capsule`, so every candidate
    encloses the points.
    """
    from scipy.optimize import minimize  # scipy comes with cvxpy and python-control

    mean = points.mean(axis=0)
    axis0 = np.linalg.eigh(np.cov((points - mean).T))[1][:, -1]
    e1 = np.cross(axis0, (1.0, 0.0, 0.0) if abs(axis0[0]) < 0.9 else (0.0, 1.0, 0.0))
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis0, e1)

    def capsule(x):
        axis = axis0 + x[0] * e1 + x[1] * e2
        return _enclosing_capsule(points, axis / np.linalg.norm(axis), mean + x[2] * e1 + x[3] * e2)

    def volume(x):
        a, b, r = capsule(x)
        return np.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r**3

    best = minimize(volume, np.zeros(4), method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-9})
    return capsule(best.x)


def link_radius() -> float:
    """How far the collision meshes reach out from the link-point polyline (m): the largest of
    :func:`link_radii` (the base's), so for any pose ``distance(x, polyline) - link_radius`` is a
    lower bound of the distance from ``x`` to the arm's surface.
    """
    return max(link_radii())


def hand_radius() -> float:
    """How far the hand (link 6, which carries the end-effector point) reaches out from that point (m)."""
    return link_radii()[-1]
