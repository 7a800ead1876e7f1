"""Domain randomization of ``WalkEnv``: the challenge drawn at every reset (MuJoCo Playground's
``randomize.py``): pushes, terrain parameters, model mismatch and sensor noise; and the push-recovery
training task, whose push magnitude follows a curriculum on the survival rate.

Everything is drawn from the env's ``np_random`` in a fixed order (pushes, terrain, then after the
loop is built the link masses and friction), so a seed gives the same episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from toro_gym._validate import check_range
from toro_gym.sim import Push, SimConfig

_INTERVAL_KEYS = ("first_push", "gap")

NOISE_PROFILE: dict[str, float] = dict(
    base_noise_pos=0.002, base_noise_vel=0.02, base_noise_angvel=0.02,
    joint_noise_pos=0.0005, joint_noise_vel=0.02, ft_noise_force=5.0, ft_noise_torque=0.5,
)
"""Sensor-noise standard deviations (SimConfig fields, SI) at ``ChallengeConfig.sensor_noise = 1``."""

TERRAIN_RANDOMIZED: tuple[str, ...] = (
    "rough_amplitude", "gravel_amplitude", "grass_amplitude", "mattress_stiffness", "mattress_damping"
)
"""``TerrainConfig`` fields scaled by ``ChallengeConfig.terrain_scale`` (each by its own factor)."""

@dataclass(frozen=True)
class ChallengeConfig:
    """Randomization drawn at every reset from the env's ``np_random`` (all off at zero).

    Pushes: horizontal forces on the torso of magnitude ``U[0.5, 1] * push_force`` in a uniformly
    random direction, lasting ``push_duration``; the first at ``push_start + U[0, 1] push_interval``,
    then every ``U[0.5, 1.5] * push_interval``. Terrain: each ``TERRAIN_RANDOMIZED`` field of the
    terrain's ``TerrainConfig`` is multiplied by ``U[1 - terrain_scale, 1 + terrain_scale]``. Model
    mismatch (the MuJoCo model only: the controller's pinocchio model keeps the nominal values):
    every robot link's mass and inertia by ``U[1 - mass_scale, 1 + mass_scale]`` (independently),
    every geom's sliding friction by one factor ``U[1 - friction_scale, 1 + friction_scale]``.
    Sensor noise: the ``SimConfig`` noise fields set to ``sensor_noise * NOISE_PROFILE`` (the base-estimate
    noise only under the ideal estimator) and the sensor models scaled by ``1 + sensor_noise``.
    """

    push_force: float = 0.0
    """Largest push magnitude, N; 0 = no pushes."""
    push_duration: float = 0.2
    """s."""
    push_interval: float = 3.0
    """Mean time between pushes, s."""
    push_start: float = 1.0
    """No push before this time, s."""
    terrain_scale: float = 0.0
    """Relative range of the terrain-parameter randomization."""
    mass_scale: float = 0.0
    """Relative range of the link-mass error."""
    friction_scale: float = 0.0
    """Relative range of the friction error."""
    sensor_noise: float = 0.0
    """Multiple of ``NOISE_PROFILE``."""

    def __post_init__(self) -> None:
        o = "ChallengeConfig"
        check_range(o, "push_force", self.push_force, 0.0, 2000.0, "N")
        check_range(o, "push_duration", self.push_duration, 0.0, 2.0, "s", lo_open=True)
        check_range(o, "push_interval", self.push_interval, 0.1, 100.0, "s")
        check_range(o, "push_start", self.push_start, 0.0, 100.0, "s")
        check_range(o, "terrain_scale", self.terrain_scale, 0.0, 0.9)
        check_range(o, "mass_scale", self.mass_scale, 0.0, 0.5)
        check_range(o, "friction_scale", self.friction_scale, 0.0, 0.9)
        check_range(o, "sensor_noise", self.sensor_noise, 0.0, 10.0)

    @classmethod
    def default(cls) -> ChallengeConfig:
        """The calibrated challenge of ``WalkMixed-v0`` (zero-action fall rate in docs/env.md)."""
        return cls(
            push_force=80.0, push_duration=0.2, push_interval=4.0, push_start=1.0,
            terrain_scale=0.1, mass_scale=0.05, friction_scale=0.1, sensor_noise=0.2,
        )

    @classmethod
    def resolve(cls, value: bool | dict | ChallengeConfig | None) -> ChallengeConfig:
        """``True`` = :meth:`default`, ``False``/``None`` = all off, a dict overrides fields of
        :meth:`default` (unknown keys raise ``ValueError`` naming the valid ones)."""
        return _resolve(cls, value, cls.default(), cls(), "challenge")


def _resolve(cls: type, value: Any, on: Any, off: Any, arg: str) -> Any:
    """``WalkEnv``'s ``arg`` as a ``cls``: itself; ``True`` = ``on``; ``False``/``None`` = ``off``; a dict
    overrides fields of ``on`` (JSON lists become tuples; unknown keys raise ``ValueError`` naming the
    valid ones)."""
    if isinstance(value, cls):
        return value
    if value is None or value is False:
        return off
    if value is True:
        return on
    if isinstance(value, dict):
        names = [f.name for f in dataclasses.fields(cls)]
        bad = sorted(set(value) - set(names))
        if bad:
            raise ValueError(f"WalkEnv.{arg}: unknown option(s) {bad}; valid: {names}")
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
        return dataclasses.replace(on, **fields)
    raise ValueError(f"WalkEnv.{arg} = {value!r}: must be a bool, a dict of {cls.__name__} fields or one")


def episode_config(base: SimConfig, challenge: ChallengeConfig, rng: np.random.Generator,
                   episode_seconds: float) -> SimConfig:
    """``base`` (the terrain's default experiment) with this episode's pushes, terrain parameters and
    sensor noise drawn from ``rng``."""
    ch = challenge
    changes: dict[str, Any] = {}
    if ch.push_force > 0:
        pushes = []
        t = ch.push_start + rng.uniform(0.0, 1.0) * ch.push_interval
        while t < episode_seconds:
            mag = ch.push_force * rng.uniform(0.5, 1.0)
            ang = rng.uniform(0.0, 2.0 * math.pi)
            pushes.append(Push(float(t), (mag * math.cos(ang), mag * math.sin(ang)), ch.push_duration))
            t += ch.push_interval * rng.uniform(0.5, 1.5)
        changes["pushes"] = tuple(pushes)
    if ch.terrain_scale > 0:
        tc = base.terrain
        s = ch.terrain_scale
        scaled = {n: getattr(tc, n) * rng.uniform(1.0 - s, 1.0 + s) for n in TERRAIN_RANDOMIZED}
        changes["terrain"] = dataclasses.replace(tc, **scaled)
    if ch.sensor_noise > 0:
        ideal = base.base_estimator == "ideal"  # noise on the base estimate only where it is the truth
        noise = {n: s for n, s in NOISE_PROFILE.items() if ideal or not n.startswith("base_")}
        changes.update({n: ch.sensor_noise * s for n, s in noise.items()})
        changes["sensors"] = base.sensors.scaled(1.0 + ch.sensor_noise)
    return dataclasses.replace(base, **changes) if changes else base


def apply_model_mismatch(model: mujoco.MjModel, data: mujoco.MjData, robot_root: int,
                         challenge: ChallengeConfig, rng: np.random.Generator) -> None:
    """Scale the simulated robot's link masses and inertias (every body under ``robot_root``) and the
    geoms' sliding friction, drawn from ``rng``; the controller keeps its nominal model."""
    ch, m = challenge, model
    if ch.mass_scale > 0:
        robot = np.flatnonzero(m.body_rootid == robot_root)
        s = rng.uniform(1.0 - ch.mass_scale, 1.0 + ch.mass_scale, robot.size)
        m.body_mass[robot] *= s
        m.body_inertia[robot] *= s[:, None]
    if ch.friction_scale > 0:
        m.geom_friction[:, 0] *= rng.uniform(1.0 - ch.friction_scale, 1.0 + ch.friction_scale)
    if ch.mass_scale > 0 or ch.friction_scale > 0:
        mujoco.mj_forward(m, data)


@dataclass(frozen=True)
class PushTaskConfig:
    """The push-recovery training task (``WalkEnv(push_task=...)``, ``toro_gym/WalkPush-v0``).

    Every episode gets one to ``max_pushes`` pushes on the torso (the number uniform), each lasting
    ``duration``, in a uniformly random horizontal direction: the first at ``U[first_push]`` s, each
    next one ``U[gap]`` s after the last, none later than ``recovery`` s before the episode's end (so
    that a fall it causes is inside the episode). The walk has started by ``first_push[0]``, so the
    pushes land at a random gait phase. The impulse is ``U[0.5, 1] * impulse(level)`` with
    ``impulse(level) = impulse_min + level (impulse_max - impulse_min)``, the level in [0, 1]
    following :func:`curriculum_update` (legged_gym's terrain curriculum, on the survival rate).
    """

    max_pushes: int = 2
    """Largest number of pushes per episode (1..max_pushes, uniformly)."""
    duration: float = 0.1
    """Each push's duration, s (the push benchmark's)."""
    impulse_min: float = 10.0
    """The largest impulse at level 0, N s."""
    impulse_max: float = 60.0
    """The largest impulse at level 1, N s."""
    first_push: tuple[float, float] = (1.5, 3.0)
    """Time range of the first push, s."""
    gap: tuple[float, float] = (1.5, 2.5)
    """Time range between pushes, s."""
    recovery: float = 1.5
    """No push later than this before the episode's end, s."""
    level: float = 0.2
    """The curriculum's initial level."""
    window: int = 32
    """Finished episodes per curriculum update."""
    raise_above: float = 0.8
    """The level rises by ``level_step`` when the survival rate over a window is at least this."""
    lower_below: float = 0.5
    """The level falls by ``level_step`` when the survival rate over a window is below this."""
    level_step: float = 0.05
    """Change of the level per update."""

    def __post_init__(self) -> None:
        o = "PushTaskConfig"
        if not isinstance(self.max_pushes, int) or isinstance(self.max_pushes, bool):
            raise ValueError(f"{o}.max_pushes = {self.max_pushes!r}: must be an integer in [1, 10]")
        check_range(o, "max_pushes", self.max_pushes, 1, 10)
        check_range(o, "duration", self.duration, 0.0, 1.0, "s", lo_open=True)
        check_range(o, "impulse_min", self.impulse_min, 0.0, 500.0, "N s")
        check_range(o, "impulse_max", self.impulse_max, self.impulse_min, 500.0, "N s")
        for name in _INTERVAL_KEYS:
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2:
                raise ValueError(f"{o}.{name} = {lo_hi!r}: must be (lo, hi), s")
            check_range(o, f"{name}[0]", lo_hi[0], 0.0, 100.0, "s")
            check_range(o, f"{name}[1]", lo_hi[1], lo_hi[0], 100.0, "s")
        check_range(o, "recovery", self.recovery, 0.0, 100.0, "s")
        check_range(o, "level", self.level, 0.0, 1.0)
        if not isinstance(self.window, int) or isinstance(self.window, bool):
            raise ValueError(f"{o}.window = {self.window!r}: must be an integer in [1, 100000]")
        check_range(o, "window", self.window, 1, 100_000)
        check_range(o, "lower_below", self.lower_below, 0.0, 1.0)
        check_range(o, "raise_above", self.raise_above, self.lower_below, 1.0)
        check_range(o, "level_step", self.level_step, 0.0, 1.0)

    @classmethod
    def resolve(cls, value: bool | dict | PushTaskConfig | None) -> PushTaskConfig | None:
        """``True`` = the defaults, ``False``/``None`` = no push task, a dict overrides fields of the
        defaults (unknown keys raise ``ValueError`` naming the valid ones)."""
        return _resolve(cls, value, cls(), None, "push_task")

    def impulse(self, level: float) -> float:
        """The largest impulse at curriculum ``level``, N s."""
        return self.impulse_min + level * (self.impulse_max - self.impulse_min)


def push_task_pushes(task: PushTaskConfig, level: float, rng: np.random.Generator,
                     episode_seconds: float) -> tuple[Push, ...]:
    """One episode's pushes of the push-recovery task at curriculum ``level``, drawn from ``rng``."""
    n = int(rng.integers(1, task.max_pushes + 1))
    latest = episode_seconds - task.recovery
    pushes = []
    t = float(rng.uniform(*task.first_push))
    for _ in range(n):
        impulse = task.impulse(level) * rng.uniform(0.5, 1.0)
        ang = rng.uniform(0.0, 2.0 * math.pi)
        if t <= latest:
            force = impulse / task.duration
            pushes.append(Push(t, (force * math.cos(ang), force * math.sin(ang)), task.duration))
        t += float(rng.uniform(*task.gap))
    return tuple(pushes)


def curriculum_update(level: float, survival: float, task: PushTaskConfig) -> float:
    """The next curriculum level after a window of episodes survived at rate ``survival``: up by
    ``level_step`` at ``survival >= raise_above``, down by it below ``lower_below``, kept in [0, 1]."""
    if survival >= task.raise_above:
        level += task.level_step
    elif survival < task.lower_below:
        level -= task.level_step
    return min(1.0, max(0.0, level))
