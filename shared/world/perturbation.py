"""Perturbations of the perfect simulator: named levels and per-field settings (``EnvConfig.perturb``).

The paper's first limitation is the gap between simulation and reality: "sensor
noise, actuation delays, and environmental variability"; its future work names
domain randomisation. A perturbation changes what the controllers *sense* and
how their commands *act*, never what the task measures: the env keeps the true
simulator for the reward, success, collision and the clearance in ``info`` and
hands every controller the same sensed view of it
(:class:`arl.shared.world.sensing.SensedWorld`).

The families (one field each, units in the field's name or docstring):

* sensing: Gaussian noise on the joint angles and on the obstacle centres, and
  obstacle velocities estimated from those noisy centres by a constant-velocity
  Kalman filter (:mod:`arl.shared.world.estimation`) instead of handed over;
* latency: the observation is ``observation_delay`` control steps old, and a
  command acts ``actuation_delay`` steps after it is sent;
* actuation: each joint tracks its commanded rate with a gain drawn once per
  episode and Gaussian noise every step; in 3D the link masses and the joint
  damping are drawn once per episode (a stage without such dynamics ignores
  ``mass_spread`` and ``damping_spread``: the 2D arm's kinematic motors track
  their rates whatever the links weigh);
* obstacle motion beyond constant velocity (:class:`arl.shared.world.obstacles.ObstacleMotion`):
  random acceleration, a weave, sudden stops and sharp turns, and
  obstacles that steer toward the end effector.

The numbers of each named level are :data:`PERTURBATION_LEVELS`, the one table
the README shows. ``PerturbConfig`` picks a level and may override any field
(``None``: the level's value); ``randomize`` draws a level per episode
(domain randomisation) from the episode's own seeded generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from arl.shared.config import Section, require

#: level -> the value of every perturbation field; ``none`` is the perfect simulator
PERTURBATION_LEVELS: dict[str, dict[str, float | int | bool]] = {
    "none": {"joint_noise_deg": 0.0, "obstacle_noise": 0.0, "estimate_velocities": False,
             "observation_delay": 0, "actuation_delay": 0, "rate_gain_error": 0.0, "rate_noise": 0.0,
             "mass_spread": 0.0, "damping_spread": 0.0, "obstacle_accel": 0.0, "turn_rate_deg": 0.0,
             "sudden_rate": 0.0, "pursuers": 0},
    "mild": {"joint_noise_deg": 0.5, "obstacle_noise": 0.005, "estimate_velocities": True,
             "observation_delay": 0, "actuation_delay": 0, "rate_gain_error": 0.05, "rate_noise": 0.01,
             "mass_spread": 0.1, "damping_spread": 0.2, "obstacle_accel": 0.05, "turn_rate_deg": 20.0,
             "sudden_rate": 0.0, "pursuers": 0},
    "moderate": {"joint_noise_deg": 1.0, "obstacle_noise": 0.01, "estimate_velocities": True,
                 "observation_delay": 0, "actuation_delay": 1, "rate_gain_error": 0.1, "rate_noise": 0.02,
                 "mass_spread": 0.2, "damping_spread": 0.5, "obstacle_accel": 0.1, "turn_rate_deg": 45.0,
                 "sudden_rate": 0.0, "pursuers": 0},
    "harsh": {"joint_noise_deg": 2.0, "obstacle_noise": 0.02, "estimate_velocities": True,
              "observation_delay": 1, "actuation_delay": 2, "rate_gain_error": 0.2, "rate_noise": 0.05,
              "mass_spread": 0.3, "damping_spread": 0.9, "obstacle_accel": 0.2, "turn_rate_deg": 90.0,
              "sudden_rate": 0.1, "pursuers": 1},
}
LEVEL_NAMES = tuple(PERTURBATION_LEVELS)
#: the fields a level sets (the table's columns)
PERTURBATION_FIELDS = tuple(PERTURBATION_LEVELS["none"])


@dataclass(frozen=True)
class Perturbation:
    """The perturbation of one episode: every field of :data:`PERTURBATION_LEVELS` with its value."""

    level: str
    joint_noise_deg: float
    obstacle_noise: float
    estimate_velocities: bool
    observation_delay: int
    actuation_delay: int
    rate_gain_error: float
    rate_noise: float
    mass_spread: float
    damping_spread: float
    obstacle_accel: float
    turn_rate_deg: float
    sudden_rate: float
    pursuers: int
    filter_accel: float

    @property
    def active(self) -> bool:
        """False when every field is at ``none``'s value: the controllers then see the simulator itself."""
        return any(getattr(self, name) != PERTURBATION_LEVELS["none"][name] for name in PERTURBATION_FIELDS)

    @property
    def moves_obstacles(self) -> bool:
        """True when obstacles leave constant velocity (acceleration, turns, sudden events, pursuit)."""
        return bool(self.obstacle_accel or self.turn_rate_deg or self.sudden_rate or self.pursuers)


@dataclass
class PerturbConfig(Section):
    """Which perturbation the env applies (``EnvConfig.perturb``); every field None takes the level's value.

    ``--set env.perturb=moderate`` picks a level; ``--set env.perturb.obstacle_noise=0.02`` changes one
    field on top of it (units below, levels in :data:`PERTURBATION_LEVELS`).
    """

    level: str = "none"
    """Named level: none (the perfect simulator), mild, moderate or harsh."""
    randomize: tuple[str, ...] = ()
    """Domain randomisation: draw one of these levels per episode from the episode's seeded generator
    (the fields set below still override it); empty: always ``level``."""
    joint_noise_deg: float | None = None
    """Standard deviation (degrees) of the Gaussian noise on every sensed joint angle, drawn every step."""
    obstacle_noise: float | None = None
    """Standard deviation (m) of the Gaussian noise on every sensed obstacle centre, per axis, every step."""
    estimate_velocities: bool | None = None
    """Obstacle velocities (and centres) from a constant-velocity Kalman filter on the sensed centres,
    instead of the simulator's velocities."""
    observation_delay: int | None = None
    """Control steps by which everything sensed lags the simulator."""
    actuation_delay: int | None = None
    """Control steps between sending a command and the arm executing it."""
    rate_gain_error: float | None = None
    """Each joint tracks its commanded rate times a gain drawn per episode uniformly in 1 +- this."""
    rate_noise: float | None = None
    """Standard deviation (rad/s) of Gaussian noise added to every executed joint rate, every step."""
    mass_spread: float | None = None
    """Link masses scaled per episode by a factor uniform in 1 +- this (3D; ignored in 2D)."""
    damping_spread: float | None = None
    """Joint damping scaled per episode by a factor uniform in 1 +- this (3D; ignored in 2D)."""
    obstacle_accel: float | None = None
    """Standard deviation (m/s^2, per axis) of a random acceleration of every moving obstacle."""
    turn_rate_deg: float | None = None
    """Moving obstacles weave, turning at up to this rate (degrees/s) one way and back (2-6 s a period);
    pursuers turn toward the end effector at up to this rate."""
    sudden_rate: float | None = None
    """Sudden events per second per moving obstacle: half of them a 1 s stop, half a 60-120 degree turn."""
    pursuers: int | None = None
    """How many moving obstacles steer toward the end effector instead of turning at random."""
    filter_accel: float = 0.5
    """The Kalman filter's process noise: the acceleration (m/s^2, standard deviation) it allows an
    obstacle; larger follows turns sooner and smooths the noise less."""
    draw: int = 0
    """Which draw of the perturbation's random streams (noise, tracking error, obstacle motion, the
    randomised level): 0 the one the episode's seed gives; another number an independent one, so the
    same scene can be seen through other noise (``arl robustness --draws``)."""

    def __post_init__(self):
        self.randomize = tuple(self.randomize)
        require(self.level in PERTURBATION_LEVELS, "level",
                f"must be one of {', '.join(LEVEL_NAMES)}, got {self.level!r}")
        unknown = [name for name in self.randomize if name not in PERTURBATION_LEVELS]
        require(not unknown, "randomize", f"has unknown level(s) {', '.join(map(repr, unknown))}; "
                f"known: {', '.join(LEVEL_NAMES)}")
        for name in ("joint_noise_deg", "obstacle_noise", "rate_gain_error", "rate_noise", "mass_spread",
                     "damping_spread", "obstacle_accel", "turn_rate_deg", "sudden_rate"):
            value = getattr(self, name)
            require(value is None or (math.isfinite(value) and value >= 0), name,
                    f"must be a number >= 0 (or null for the level's value), got {value}")
        for name in ("observation_delay", "actuation_delay", "pursuers"):
            value = getattr(self, name)
            require(value is None or value >= 0, name,
                    f"must be a whole number >= 0 (or null for the level's value), got {value}")
        for name in ("rate_gain_error", "mass_spread", "damping_spread"):
            value = getattr(self, name)
            require(value is None or value < 1.0, name, f"must be < 1 (a factor 1 +- it stays positive), got {value}")
        require(isinstance(self.draw, int) and not isinstance(self.draw, bool) and self.draw >= 0, "draw",
                f"must be a whole number >= 0, got {self.draw!r}")
        require(math.isfinite(self.filter_accel) and self.filter_accel > 0, "filter_accel",
                f"must be a number > 0 (m/s^2), got {self.filter_accel}")

    @property
    def enabled(self) -> bool:
        """True when some episode can be perturbed: a level other than none, a field set, or randomisation."""
        return bool(self.randomize) or resolve_perturbation(self).active

    def overrides(self) -> dict[str, float | int | bool]:
        """The fields set explicitly (not None), which apply on top of any level."""
        return {name: getattr(self, name) for name in PERTURBATION_FIELDS if getattr(self, name) is not None}


def resolve_perturbation(config: PerturbConfig, level: str | None = None) -> Perturbation:
    """The numbers of one episode: ``level`` (default ``config.level``) from the table, the set fields on top."""
    name = config.level if level is None else level
    values = {**PERTURBATION_LEVELS[name], **config.overrides()}
    return Perturbation(level=name, filter_accel=config.filter_accel, **values)


def perturb_config(value: PerturbConfig | str | dict | None) -> PerturbConfig:
    """``EnvConfig.perturb`` as a :class:`PerturbConfig`: a level name, a dict of its fields, or the config."""
    if value is None:
        return PerturbConfig()
    if isinstance(value, PerturbConfig):
        return value
    if isinstance(value, str):
        require(value in PERTURBATION_LEVELS, "perturb",
                f"must be a level ({', '.join(LEVEL_NAMES)}) or a section of PerturbConfig fields, got {value!r}")
        return PerturbConfig(level=value)
    return PerturbConfig.from_dict(dict(value), "perturb")


assert {f.name for f in fields(Perturbation)} == {"level", "filter_accel", *PERTURBATION_FIELDS}
assert all(set(row) == set(PERTURBATION_FIELDS) for row in PERTURBATION_LEVELS.values())
