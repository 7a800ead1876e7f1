"""Gait parameters, footstep plans and the contact schedule (paper Section II).

A plan starts and ends standing in double support. Its phases, in order::

    DS_init (t_init) | SS_1 (t_ss) DS_1 (t_ds) | SS_2 ... | SS_N (t_ss) | DS_final (t_final)

During ``SS_k`` the foot of step k swings to its target and the other foot is the stance foot.

**Parametric plans** (``FootstepPlan.from_gait``): from the initial feet, the path starts at their
midpoint with their mean yaw. Step k < N advances the path point by ``step_length`` along the
heading ``psi_k = psi_0 + k * yaw_per_step`` and puts the swing foot ``step_width / 2`` to its side
of the path, so consecutive footsteps are ``step_length`` apart (speed = step_length / (t_ss +
t_ds)). The last step N is the closing step: it lands beside the other foot (same path point
and heading), so the plan ends with the feet side by side. With N = 1 that step is a step in
place onto the nominal width. ``step_length`` may be negative (walking backward) or zero
(stepping in place); ``yaw_per_step`` turns the path (with ``step_length = 0``, turning in
place). Flat ground: every planned footstep is at the mean height of the initial feet.

**Explicit plans** (``FootstepPlan.from_poses``): any sequence of ``(foot, pose)``; the same foot
may step twice in a row. Yaw is unwrapped per foot so no swing turns by more than pi.

**Contact schedule**: a foot is in contact from touchdown up to lift-off. Its contact weight
(for the controller's continuous wrench transitions, paper eq. (25)) ramps 0 -> 1 over the
``t_a`` after touchdown and 1 -> 0 over the ``t_a`` before lift-off. ``t_a <= t_ds, t_init,
t_final`` keeps both ramps inside double support, so a single-support stance foot always has
weight 1.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from toro_gym._validate import check_choice, check_range
from toro_gym.constants import COM_HEIGHT, FEET, LEFT, RIGHT

DS, SS = 0, 1
"""Phase kinds."""


@dataclass(frozen=True)
class GaitConfig:
    """Walking parameters. Invalid values raise ``ValueError`` naming the field and its range.

    ``step_length``, ``step_width``, ``n_steps``, ``first_swing`` and ``yaw_per_step`` shape the
    parametric footstep plan (``FootstepPlan.from_gait``); the remaining fields (timing, heights,
    transitions) are used by ``WalkingReference`` for any plan, explicit ones included.
    """

    step_length: float = 0.15
    """m, distance between consecutive footsteps along the path; < 0 walks backward, 0 in place."""
    step_width: float = 0.2
    """m, lateral distance between the foot centres."""
    n_steps: int = 6
    """Footsteps (swing phases), the closing step included; 0 = standing (constant reference)."""
    t_ss: float = 0.7
    """s, single-support (swing) time."""
    t_ds: float = 0.3
    """s, double-support time between steps."""
    t_init: float = 1.0
    """s, initial double support before the first lift-off (holds the standing-to-walking waypoint)."""
    t_final: float = 1.0
    """s, final double support; the reference is at rest at its end."""
    first_swing: str = "left"
    """'left' or 'right': the foot of the first step."""
    yaw_per_step: float = 0.0
    """rad, heading change per (non-closing) step."""
    step_height: float = 0.05
    """m, swing apex above the higher of lift-off and touchdown (the mattress experiment: 0.15)."""
    com_height: float = COM_HEIGHT
    """m, dz: the VRP height above the feet; b = sqrt(dz / g)."""
    t_a: float = 0.1
    """s, wrench transition duration T_a after touchdown and before lift-off."""
    swing_apex: float = 0.5
    """Fraction of the swing time at which the foot reaches its apex (end of the up polynomial)."""
    swing_horizontal_end: float = 1.0
    """Fraction of the swing time at which the horizontal motion ends (>= swing_apex; 1 = one
    quintic over the whole swing, as in the paper); < 1 lands the foot vertically, which clears the
    edge of a raised surface ahead (the mattress)."""
    swing_horizontal_start: float = 0.0
    """Fraction of the swing time at which the horizontal motion starts (<= swing_apex; 0 = the
    paper's); > 0 lifts the foot vertically first, which clears the edge of a raised surface just
    ahead of a trailing foot (a mattress patch of the mixed course)."""
    edge_contacts: bool = False
    """Walk with edge contacts (paper Section II-B): before each lift-off of a foot at least a sole length
    behind the stance foot, the rear foot's CoP moves to its front edge, then the foot pivots on that edge
    (its pitch a quintic) and lifts off at the pivot's largest angular velocity
    (``toro_gym.planning.edge``). Off by default: the default gaits' 0.15 m steps are shorter than the
    sole, so they do not pivot anyway."""
    toe_off_pitch: float = 0.4
    """rad, the rear sole's pitch (toe down) at lift-off with ``edge_contacts``."""
    cop_shift: float = 0.5
    """Fraction of the double support before a lift-off over which the rear foot's CoP moves to its
    front edge with ``edge_contacts``; the pivot takes the rest."""

    def __post_init__(self) -> None:
        o = "GaitConfig"
        check_range(o, "step_length", self.step_length, -0.6, 0.8, "m")
        check_range(o, "step_width", self.step_width, 0.1, 0.6, "m")
        if not isinstance(self.n_steps, (int, np.integer)) or isinstance(self.n_steps, bool):
            raise ValueError(f"{o}.n_steps = {self.n_steps!r}: must be an integer in [0, 1000]")
        check_range(o, "n_steps", int(self.n_steps), 0, 1000)
        check_range(o, "t_ss", self.t_ss, 0.1, 5.0, "s")
        check_range(o, "t_ds", self.t_ds, 0.02, 5.0, "s")
        check_range(o, "t_init", self.t_init, 0.2, 10.0, "s")
        check_range(o, "t_final", self.t_final, 0.2, 10.0, "s")
        check_choice(o, "first_swing", self.first_swing, FEET)
        check_range(o, "yaw_per_step", self.yaw_per_step, -0.8, 0.8, "rad")
        check_range(o, "step_height", self.step_height, 0.0, 0.4, "m")
        check_range(o, "com_height", self.com_height, 0.2, 2.0, "m")
        check_range(
            o,
            "t_a",
            self.t_a,
            0.0,
            min(self.t_ds, self.t_init, self.t_final),
            "s (at most t_ds, t_init, t_final)",
        )
        check_range(o, "swing_apex", self.swing_apex, 0.1, 0.9)
        check_range(o, "swing_horizontal_end", self.swing_horizontal_end, self.swing_apex, 1.0)
        check_range(o, "swing_horizontal_start", self.swing_horizontal_start, 0.0, self.swing_apex)
        if not isinstance(self.edge_contacts, (bool, np.bool_)):
            raise ValueError(f"{o}.edge_contacts = {self.edge_contacts!r}: must be a bool")
        check_range(o, "toe_off_pitch", self.toe_off_pitch, 0.0, 0.8, "rad", lo_open=True)
        check_range(o, "cop_shift", self.cop_shift, 0.0, 1.0, lo_open=True, hi_open=True)


def check_timing(owner: str, t_ss: float, t_ds: float, t_a: float) -> None:
    """The ranges of ``GaitConfig.t_ss`` / ``t_ds`` for a replanned timing, ``t_ds >= t_a`` included."""
    check_range(owner, "t_ss", t_ss, 0.1, 5.0, "s")
    check_range(owner, "t_ds", t_ds, max(0.02, t_a), 5.0, "s (at least 0.02 and t_a)")


@dataclass(frozen=True)
class FootPose:
    """Pose of a sole centre in the world frame; orientation R = Rz(yaw) Ry(pitch) Rx(roll)."""

    x: float
    y: float
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    @classmethod
    def from_arrays(
        cls, pos: Iterable[float], rpy: Iterable[float] | None = None, yaw: float | None = None
    ) -> FootPose:
        p = [float(v) for v in pos]
        r = [0.0, 0.0, 0.0] if rpy is None else [float(v) for v in rpy]
        if yaw is not None:
            r[2] = float(yaw)
        if len(p) != 3 or len(r) != 3:
            raise ValueError(f"FootPose needs a 3-vector position and rpy, got {p!r}, {r!r}")
        if not all(math.isfinite(v) for v in (*p, *r)):
            raise ValueError(f"FootPose must be finite, got pos={p!r}, rpy={r!r}")
        return cls(*p, *r)

    @property
    def pos(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    @property
    def rpy(self) -> np.ndarray:
        return np.array([self.roll, self.pitch, self.yaw])

    def as_vector(self) -> np.ndarray:
        """``[x, y, z, roll, pitch, yaw]``."""
        return np.array([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])


@dataclass(frozen=True)
class Footstep:
    """Step k: ``foot`` (LEFT = 0, RIGHT = 1) swings to ``pose``."""

    foot: int
    pose: FootPose


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class FootstepPlan:
    """Initial feet ``(left, right)`` and the footsteps, in order."""

    initial: tuple[FootPose, FootPose]
    steps: tuple[Footstep, ...]

    def __post_init__(self) -> None:
        if len(self.initial) != 2 or not all(isinstance(p, FootPose) for p in self.initial):
            raise ValueError("FootstepPlan.initial must be (left, right) FootPose")
        for k, s in enumerate(self.steps):
            if s.foot not in (LEFT, RIGHT):
                raise ValueError(f"FootstepPlan.steps[{k}].foot = {s.foot!r}: must be 0 (left) or 1 (right)")

    @classmethod
    def from_poses(
        cls, initial: Sequence[FootPose], steps: Iterable[tuple[int | str, FootPose]]
    ) -> FootstepPlan:
        """Explicit plan; feet are given as 0/1 or 'left'/'right'. Yaw is unwrapped per foot."""
        last_yaw = [initial[LEFT].yaw, initial[RIGHT].yaw]
        out = []
        for k, (foot, pose) in enumerate(steps):
            if isinstance(foot, str):
                check_choice(f"FootstepPlan.steps[{k}]", "foot", foot, FEET)
                foot = FEET.index(foot)
            if foot not in (LEFT, RIGHT):
                raise ValueError(f"FootstepPlan.steps[{k}].foot = {foot!r}: must be 0 (left) or 1 (right)")
            yaw = last_yaw[foot] + _wrap(pose.yaw - last_yaw[foot])
            last_yaw[foot] = yaw
            out.append(Footstep(int(foot), FootPose(pose.x, pose.y, pose.z, pose.roll, pose.pitch, yaw)))
        return cls((initial[LEFT], initial[RIGHT]), tuple(out))

    @classmethod
    def from_gait(cls, cfg: GaitConfig, left: FootPose, right: FootPose) -> FootstepPlan:
        """The parametric plan described in the module docstring."""
        psi0 = math.atan2(math.sin(left.yaw) + math.sin(right.yaw), math.cos(left.yaw) + math.cos(right.yaw))
        cx, cy = 0.5 * (left.x + right.x), 0.5 * (left.y + right.y)
        z = 0.5 * (left.z + right.z)
        foot = FEET.index(cfg.first_swing)
        n = int(cfg.n_steps)
        steps: list[tuple[int, FootPose]] = []
        psi = psi0
        for k in range(1, n + 1):
            if k < n:
                psi = psi0 + k * cfg.yaw_per_step
                cx += cfg.step_length * math.cos(psi)
                cy += cfg.step_length * math.sin(psi)
            side = 1.0 if foot == LEFT else -1.0
            half = 0.5 * cfg.step_width * side
            pose = FootPose(cx - half * math.sin(psi), cy + half * math.cos(psi), z, 0.0, 0.0, psi)
            steps.append((foot, pose))
            foot = 1 - foot
        return cls.from_poses((left, right), steps)

    def feet_before(self, k: int) -> tuple[FootPose, FootPose]:
        """Poses of (left, right) before step k (k = len(steps): the final stance)."""
        feet = list(self.initial)
        for s in self.steps[:k]:
            feet[s.foot] = s.pose
        return feet[LEFT], feet[RIGHT]

    @property
    def final(self) -> tuple[FootPose, FootPose]:
        return self.feet_before(len(self.steps))


@dataclass(frozen=True)
class Phase:
    kind: int
    """DS = 0 or SS = 1."""
    t_start: float
    t_end: float
    swing_foot: int
    """The swinging foot in SS, -1 in DS."""
    step_index: int
    """0 before the first lift-off; k (1-based) from the lift-off of step k to that of step k + 1."""

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(frozen=True)
class TransitionWindow:
    """A wrench transition: ``kind`` is 'touchdown' (weight 0 -> 1) or 'liftoff' (1 -> 0)."""

    foot: int
    kind: str
    t_start: float
    t_end: float


class ContactSchedule:
    """Phase timing of a plan: which foot is in contact at t, and the transition windows."""

    def __init__(
        self,
        steps: Sequence[Footstep],
        t_init: float,
        ss: Sequence[float],
        ds: Sequence[float],
        t_final: float,
        t_a: float,
    ):
        n = len(steps)
        if len(ss) != n or len(ds) != max(n - 1, 0):
            raise ValueError(f"{n} steps need {n} single-support and {max(n - 1, 0)} double-support times")
        self.t_a = float(t_a)
        self.t_a_eff = self.t_a if self.t_a >= 1e-9 else 0.0
        """t_a used for the weights: below 1 ns the ramps are steps."""
        kinds, starts, durs, swing, step_idx = [], [], [], [], []
        t = 0.0

        def add(kind: int, dur: float, foot: int, k: int) -> None:
            nonlocal t
            kinds.append(kind)
            starts.append(t)
            durs.append(float(dur))
            swing.append(foot)
            step_idx.append(k)
            t += float(dur)

        if n == 0:
            add(DS, t_init + t_final, -1, 0)
        else:
            add(DS, t_init, -1, 0)
            for k, s in enumerate(steps):
                add(SS, ss[k], s.foot, k + 1)
                add(DS, ds[k] if k < n - 1 else t_final, -1, k + 1)
        self.kinds = kinds
        self.starts = starts
        self.durations = durs
        self.swing_foot = swing
        self.step_index = step_idx
        self.duration = t
        self.ends = [s + d for s, d in zip(starts, durs)]
        # per foot: swing intervals [lift-off, touchdown)
        self.swings: tuple[list[tuple[float, float, int]], list[tuple[float, float, int]]] = ([], [])
        for i, kind in enumerate(kinds):
            if kind == SS:
                self.swings[swing[i]].append((starts[i], self.ends[i], step_idx[i] - 1))

    @property
    def n_phases(self) -> int:
        return len(self.kinds)

    @property
    def phases(self) -> tuple[Phase, ...]:
        return tuple(
            Phase(k, s, e, f, i)
            for k, s, e, f, i in zip(self.kinds, self.starts, self.ends, self.swing_foot, self.step_index)
        )

    @property
    def phase_times(self) -> np.ndarray:
        """Phase boundaries ``(n_phases + 1,)``: 0, end of DS_init, end of SS_1, ..., duration."""
        return np.array([*self.starts, self.duration])

    def phase_index(self, t: float) -> int:
        return min(max(bisect_right(self.starts, t) - 1, 0), len(self.starts) - 1)

    def in_contact(self, t: float) -> tuple[bool, bool]:
        """Contact of (left, right): true from touchdown up to (excluding) lift-off."""
        i = self.phase_index(t)
        f = self.swing_foot[i] if self.starts[i] <= t < self.ends[i] else -1
        return f != LEFT, f != RIGHT

    def contact_weight(self, t: float, foot: int) -> float:
        """1 in stance, 0 in swing, linear over t_a after touchdown and before lift-off."""
        t_td, t_lo = -math.inf, math.inf
        for lo, td, _ in self.swings[foot]:
            if lo <= t < td:
                return 0.0
            if td <= t:
                t_td = td
            elif t < lo:
                t_lo = lo
                break
        if self.t_a_eff <= 0.0:
            return 1.0
        return max(0.0, min(1.0, (t - t_td) / self.t_a_eff, (t_lo - t) / self.t_a_eff))

    def transition_windows(self) -> tuple[TransitionWindow, ...]:
        """Every touchdown and lift-off window of duration t_a, in time order."""
        out = []
        for foot in (LEFT, RIGHT):
            for lo, td, _ in self.swings[foot]:
                out.append(TransitionWindow(foot, "liftoff", lo - self.t_a, lo))
                out.append(TransitionWindow(foot, "touchdown", td, td + self.t_a))
        return tuple(sorted(out, key=lambda w: (w.t_start, w.foot)))
