"""Obstacle motion model, shared by both stages (n-dimensional).

The paper's obstacles are "dynamic obstacles with customizable positions and
sizes" (section III-A). Here each obstacle is a disc (2D) or sphere (3D) moving
at constant velocity and reflecting elastically off the workspace box, so that
its surface never leaves the box. Contact with the arm does not push it: the
obstacles are kinematic.

Beyond constant velocity (a perturbation, :mod:`arl.shared.world.perturbation`),
:class:`ObstacleMotion` changes the moving obstacles' velocities once per
control period, before the world moves them (``World.steer_obstacles``):

    v <- R(omega(t) dt) v,  omega(t) = +-W cos(2 pi t / T)     a weave about the starting course
    v <- v + a dt xi,   xi ~ N(0, I)           random acceleration, speed capped at 1.5 |v_0|
    at rate lambda: stop for 1 s, or turn by 60-120 degrees    sudden events
    pursuer: v turned toward (ee - o) by at most omega_max dt   steering toward the arm

The weave turns each moving obstacle at up to ``W`` (drawn per obstacle between half
and all of ``turn_rate``) one way and back, with a period ``T`` of 2-6 s, in a plane
(3D: about an axis perpendicular to its starting velocity): its heading swings
``+-W T / 2 pi sin(2 pi t / T)`` about the course it started on. Why a weave
and not a steady turn: at 45 degrees a second a steady turn runs an obstacle round a
full circle in 8 s, through the whole workspace, so it rewrites the scene (the
crossing obstacle no longer crosses, others sweep the arm's base, where no link can
get out of the way); a weave keeps the scene's course on average and swings off it
by up to ``W T / 2 pi`` (up to 43 degrees at 45 degrees a second), which is what a
constant-velocity prediction gets wrong. The sudden turns and the pursuers are what rewrite courses.

An obstacle that starts at rest stays at rest (a wall stays a wall).

Given the arm's fixed base (``base``: a segment and the distance to keep from it), a moving obstacle
bounces off it as off the workspace's walls: its velocity is mirrored about the normal from the base
whenever its next position would come within that distance and it is heading in. The scene generator
rejects every scene whose obstacles sweep the base (no joint can move it out of the way); without the
bounce, a perturbed course would put such collisions back, the same for every controller, and a
sweep would count them against all of them.
"""

from __future__ import annotations

import math

import numpy as np
from arl.shared.world.contract import ObstacleState

#: a sudden stop lasts this long (s) before the obstacle moves on at its speed
STOP_SECONDS = 1.0
#: a sudden turn is by an angle uniform in this range (degrees), either way
SUDDEN_TURN_DEG = (60.0, 120.0)
#: random acceleration never takes an obstacle faster than this multiple of its starting speed
SPEED_CAP = 1.5


def reflect_in_box(
    positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
    low: np.ndarray, high: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Fold centres back into ``[low + r, high - r]`` and flip the velocity of each axis that bounced."""
    lo = low[None, :] + radii[:, None]
    hi = high[None, :] - radii[:, None]
    return _fold(positions, velocities, lo, hi)


def _fold(positions: np.ndarray, velocities: np.ndarray, lo: np.ndarray,
          hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reflect_in_box` for the per-obstacle bounds ``lo``, ``hi`` ``(n, dim)`` of the centres."""
    if ((positions >= lo) & (positions <= hi)).all():  # the common case: no wall reached
        return positions, velocities
    p = positions.copy()
    v = velocities.copy()
    for _ in range(4):  # one fold per wall is enough for any step shorter than the box
        above = p > hi
        below = p < lo
        if not (above.any() or below.any()):
            break
        p = np.where(above, 2.0 * hi - p, p)
        p = np.where(below, 2.0 * lo - p, p)
        v = np.where(above | below, -v, v)
    # An obstacle wider than the box (or an odd start) is pinned at the centre line.
    p = np.clip(p, np.minimum(lo, hi), np.maximum(lo, hi))
    return p, v


class ObstacleField:
    """Positions, velocities and radii of up to a few obstacles, advanced in time.

    All obstacles move in one array operation per step; the centre bounds of
    :func:`reflect_in_box` (which depend only on the radii and the box) are
    computed once per radii and box. The field never changes its arrays in
    place, it replaces them, so :meth:`state` hands out the arrays themselves,
    read-only, instead of copies (once per state, however often it is asked for).
    """

    def __init__(self, dim: int, low: np.ndarray, high: np.ndarray):
        self.dim = dim
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.positions = np.zeros((0, dim))
        self.velocities = np.zeros((0, dim))
        self.radii = np.zeros(0)
        self._bounds_of: tuple | None = None  # (radii, low, high) the centre bounds were computed for
        self._state_of: tuple | None = None   # (positions, velocities, radii) the cached state copies
        self._state: ObstacleState | None = None

    def reset(self, positions, velocities, radii, low=None, high=None) -> None:
        if low is not None:
            self.low = np.asarray(low, dtype=float)
            self.high = np.asarray(high, dtype=float)
        self.positions = np.array(positions, dtype=float).reshape(-1, self.dim)
        self.velocities = np.array(velocities, dtype=float).reshape(-1, self.dim)
        self.radii = np.array(radii, dtype=float).reshape(-1)

    def _bounds(self) -> tuple:
        """The centre bounds ``lo``, ``hi`` ``(n, dim)`` and, for the per-step check, as zipped floats."""
        key = self._bounds_of
        if key is None or key[0] is not self.radii or key[1] is not self.low or key[2] is not self.high:
            lo = self.low[None, :] + self.radii[:, None]
            hi = self.high[None, :] - self.radii[:, None]
            pairs = tuple(zip(lo.ravel().tolist(), hi.ravel().tolist()))
            self._bounds_of = key = (self.radii, self.low, self.high, lo, hi, pairs)
        return key[3:]

    def peek(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``dt`` seconds ahead, without moving."""
        lo, hi, pairs = self._bounds()
        p = self.positions + dt * self.velocities
        # the common case, no wall reached, checked on floats (a handful of numbers: numpy's
        # per-call cost would be most of the step's obstacle bookkeeping)
        for x, (low, high) in zip(p.ravel().tolist(), pairs):
            if not low <= x <= high:
                return _fold(p, self.velocities, lo, hi)
        return p, self.velocities

    def advance(self, dt: float) -> None:
        self.positions, self.velocities = self.peek(dt)

    def state(self) -> ObstacleState:
        """The current obstacles, read-only (the same object until the field moves)."""
        key = self._state_of
        if key is None or key[0] is not self.positions or key[1] is not self.velocities or key[2] is not self.radii:
            for a in (self.positions, self.velocities, self.radii):
                a.flags.writeable = False
            self._state = ObstacleState(self.positions, self.velocities, self.radii)
            self._state_of = (self.positions, self.velocities, self.radii)
        return self._state


def rotate_toward(velocity: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``velocity`` turned by ``angle`` (rad) in the plane of ``velocity`` and ``axis`` (toward ``axis`` for
    a positive angle), keeping its length; unchanged when the two are parallel or the velocity is zero."""
    speed = float(np.linalg.norm(velocity))
    if speed == 0.0:
        return velocity
    u = velocity / speed
    w = axis - (axis @ u) * u
    norm = float(np.linalg.norm(w))
    if norm < 1e-12:
        return velocity
    w = w / norm
    return speed * (math.cos(angle) * u + math.sin(angle) * w)


class ObstacleMotion:
    """Velocity changes beyond constant velocity, one control period at a time (the module's equations).

    ``reset(velocities)`` at the start of an episode (which obstacles move and their speeds; each one's
    weave, amplitude, period, phase and plane, drawn from ``rng``); ``step(positions, velocities, dt, target)`` returns the velocities
    of the next period from the world's current ones (after its reflections) and the end effector
    ``target`` that pursuers steer toward.
    """

    def __init__(self, rng: np.random.Generator, accel: float = 0.0, turn_rate: float = 0.0,
                 sudden_rate: float = 0.0, pursuers: int = 0,
                 base: tuple[np.ndarray, np.ndarray, float] | None = None):
        self.rng = rng
        self.accel, self.turn_rate, self.sudden_rate, self.pursuers = accel, turn_rate, sudden_rate, pursuers
        #: the fixed base as a segment ``a b`` and the distance (m) an obstacle's surface keeps from it
        self.base = base
        self.moving = np.zeros(0, dtype=bool)
        self.radii = np.zeros(0)

    def reset(self, velocities: np.ndarray, radii: np.ndarray | None = None) -> None:
        velocities = np.asarray(velocities, dtype=float)
        self.radii = np.zeros(len(velocities)) if radii is None else np.asarray(radii, dtype=float)
        n, dim = velocities.shape
        rng = self.rng
        speed = np.linalg.norm(velocities, axis=1)
        self.moving = speed > 0.0
        self.speed = speed
        self.amplitude = self.turn_rate * rng.uniform(0.5, 1.0, size=n)
        self.period = rng.uniform(2.0, 6.0, size=n)
        self.sign = np.where(rng.random(size=n) < 0.5, -1.0, 1.0)
        self.time = 0.0
        # the axis of a 3D weave: perpendicular to the starting velocity, drawn once (2D: +z)
        self.axis = np.array([_perpendicular_of(v, rng.random()) if dim == 3 and s > 0 else np.zeros(dim)
                              for v, s in zip(velocities, speed)]).reshape(n, dim)
        self.pursuing = self.moving & (np.cumsum(self.moving) <= self.pursuers)
        self.stopped_for = np.zeros(n)
        self.heading = velocities.copy()  # the velocity a stopped obstacle resumes

    def step(self, positions: np.ndarray, velocities: np.ndarray, dt: float, target: np.ndarray) -> np.ndarray:
        out = np.array(velocities, dtype=float, copy=True)
        rng = self.rng
        omega = self.sign * self.amplitude * np.cos(2.0 * math.pi * self.time / self.period)
        self.time += dt
        for i in np.flatnonzero(self.moving):
            # the same draws every step, whatever happens, so the obstacles' paths do not depend on the arm
            event, kind, turn, side = rng.random(), rng.random(), rng.uniform(*SUDDEN_TURN_DEG), rng.random()
            kick = rng.normal(size=out.shape[1])
            if self.stopped_for[i] > 0.0:
                self.stopped_for[i] -= dt
                out[i] = 0.0 if self.stopped_for[i] > 1e-9 else self.heading[i]
                continue
            v = out[i]
            if self.pursuing[i]:
                wanted = np.asarray(target, dtype=float) - positions[i]
                cosine = v @ wanted / max(float(np.linalg.norm(v) * np.linalg.norm(wanted)), 1e-12)
                v = rotate_toward(v, wanted, min(math.acos(float(np.clip(cosine, -1.0, 1.0))), self.turn_rate * dt))
            elif self.turn_rate:
                v = turn_about(v, self.axis[i], float(omega[i]) * dt)
            if self.accel:
                v = v + self.accel * dt * kick
                speed, cap = float(np.linalg.norm(v)), SPEED_CAP * self.speed[i]
                if speed > cap:
                    v = v * (cap / speed)
            if event < self.sudden_rate * dt:
                if kind < 0.5:
                    self.stopped_for[i], self.heading[i] = STOP_SECONDS, v
                    v = np.zeros_like(v)
                elif v.shape[0] == 2:
                    v = turn_about(v, self.axis[i], math.radians(turn) * (1.0 if side < 0.5 else -1.0))
                else:
                    v = rotate_toward(v, _perpendicular_of(v, side), math.radians(turn))
            if self.base is not None:
                v = bounce_off_segment(positions[i], v, dt, self.radii[i], *self.base)
            out[i] = v
        return out


def bounce_off_segment(position: np.ndarray, v: np.ndarray, dt: float, radius: float, a: np.ndarray,
                       b: np.ndarray, keep: float) -> np.ndarray:
    """``v`` mirrored about the normal from segment ``a b`` when the ball (centre ``position``, ``radius``)
    would come within ``keep`` of it in ``dt`` heading in; else ``v`` unchanged."""
    ab = b - a
    length2 = float(ab @ ab)

    def closest(p):
        t = 0.0 if length2 == 0.0 else min(max(float((p - a) @ ab) / length2, 0.0), 1.0)
        return a + t * ab

    ahead = position + dt * v
    if float(np.linalg.norm(ahead - closest(ahead))) - radius >= keep:
        return v
    away = position - closest(position)
    norm = float(np.linalg.norm(away))
    if norm == 0.0 or float(v @ away) >= 0.0:
        return v
    n = away / norm
    return v - 2.0 * float(v @ n) * n


def turn_about(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``v`` turned by ``angle`` (rad): in 2D counter-clockwise (``axis`` unused), in 3D about the unit
    ``axis`` (Rodrigues' formula, right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    if v.shape[0] == 2:
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
    return c * v + s * np.cross(axis, v) + (1.0 - c) * (axis @ v) * axis


def _perpendicular_of(v: np.ndarray, side: float) -> np.ndarray:
    """A unit vector perpendicular to 3-vector ``v``, which one (round ``v``) fixed by ``side`` in [0, 1)."""
    u = v / max(float(np.linalg.norm(v)), 1e-12)
    w = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
    w = w / max(float(np.linalg.norm(w)), 1e-12)
    angle = 2.0 * math.pi * side
    return math.cos(angle) * w + math.sin(angle) * np.cross(u, w)
