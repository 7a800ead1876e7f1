"""What drives the baseline's falls on the mixed challenge course: one factor changed at a time.
Figures: the fall-factor and rule tables of docs/experiments.md (the rules alone on the test seeds).

    python -m studies.fall_factors --episodes 24 --seeds-from 100 --json out/fall_factors.json \
        [--variants baseline no_pushes ...] [--markdown out/fall_factors.md]

Every variant runs ``toro_gym/WalkMixed-v0`` on the same seeds (episode ``i`` is ``reset(seed=seeds_from
+ i)``) and changes one thing from the zero-action baseline: a challenge component switched off, a
terrain or controller parameter (a dotted ``SimConfig`` path, set on the env's ``base_config`` before
every reset), a constant action, or a hand-written feedback rule on the foothold residual. So it asks
two questions a residual policy depends on: which disturbance causes the falls, and whether any
handle the policy has (or a controller gain it lacks) moves the fall rate at all. The stepping
variants widen the env's foothold ranges (``env``) and move the footholds by the DCM error, optionally
predicted to the next touchdown (capture-point stepping, ``dcm_foothold_predict``). The timing
variants shorten the single support with the DCM error (``dcm_timing_scale``, optionally only its part
towards the swing foot, ``inward_timing``) or beyond a torso tilt (``tilt_reflex_deg``), from the next
step on or, with the env's ``retime_swing``, for the swing in the air too (the early-touchdown reflex).

The JSON is ``{variant: {...}}`` with ``doc``, ``fall_rate``, ``fall_rate_ci95`` (Wilson), ``falls``,
``episodes``, ``falls_by_patch`` (the mixed-course patch under the CoM at the fall), ``paired`` (against
``baseline`` on the same seeds: ``only_baseline_fell``, ``only_variant_fell``, ``both_fell`` and the
exact two-sided sign-test ``p_value`` on the discordant seeds), ``falls_by_push`` (``"<support>/<direction>"``
of each push at its onset, :func:`push_class`: ``{"pushes", "falls"}``, a push counted as a fall when the
episode falls before the next push), ``falls_by_impulse`` (the same by the push's impulse,
:func:`impulse_bin`), ``survivor_tilt_max_deg_median`` (the median over the episodes that did
not fall of the largest torso tilt, deg, sampled every env step: how close they came to the 45 deg of a
fall; None if all fell) and ``per_episode``. With the default 24 seeds a change from 12 to 8
falls is well inside the noise: read ``p_value``, not the difference.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json, map_episodes
from eval.compare import wilson_interval
from toro_gym.command import Landing
from toro_gym.constants import FOOT_WIDTH, LEFT
from toro_gym.metrics import cos_tilt, tilt_deg
from toro_gym.rules import ArmReflexConfig

ENV_ID = "toro_gym/WalkMixed-v0"


@dataclass(frozen=True)
class Variant:
    """One change from the zero-action baseline."""

    doc: str
    """What changes, in words."""
    challenge: dict[str, float] = field(default_factory=dict)
    """``ChallengeConfig`` fields replacing the course's (WalkMixed-v0's) challenge."""
    config: dict[str, Any] = field(default_factory=dict)
    """Dotted ``SimConfig`` paths (``terrain.grass_timeconst``, ``wbc.qp.cop_margin``) and their values."""
    action: dict[str, float] = field(default_factory=dict)
    """Constant action components by name (``WalkEnv.action_names``), each in [-1, 1]; others 0."""
    env: dict[str, float] = field(default_factory=dict)
    """``WalkEnv`` keyword arguments (``step_range_x``, ``step_range_y``), validated by the env."""
    dcm_foothold_gain: float = 0.0
    """K of the rule foothold offset (:func:`dcm_foothold_action`), clipped to the env's step ranges;
    0 = off. The DCM error is in the world frame, which is every step's heading frame on the straight
    course."""
    dcm_foothold_predict: bool = False
    """Scale the rule's DCM error by ``exp(tau / b)``, ``tau`` the time to the next touchdown: the error
    it grows to by then if the VRP stays on its reference (capture-point stepping)."""
    dcm_timing_scale: float = 0.0
    """Step sooner while the DCM error is large: the rule's ``t_ss`` action (:func:`dcm_timing_action`)
    reaches -1 at this horizontal DCM error beyond the dead zone, m; 0 = off. With the env's
    ``retime_swing`` it cuts the swing in the air short too. Held by :func:`latch_timing` (only
    shorter within a single support, held through the double support)."""
    dcm_timing_deadzone: float = 0.0
    """DCM error below which the timing rule does nothing, m."""
    inward_timing: bool = False
    """The timing rule reads only the DCM error's sideways part towards the swing foot
    (:func:`inward_error`, 0 when it points away), and only in single support: the one error that
    putting the swing foot down sooner can catch."""
    cut_swing_error: float = 0.0
    """Put the swing foot down within ``CUT_LANDING_S`` (``WalkingReference.cut_swing``, the short way
    down) once the DCM error towards it (:func:`inward_error`) exceeds this, m, at most once per swing
    (:func:`cut_swing_target`); 0 = off. A ``Command.landing`` sent beside the env's action, not an
    action of the env."""
    cut_sole_tilt_deg: float = 0.0
    """Cut the swing (as ``cut_swing_error`` does) once the stance sole's z axis tilts more than this
    from the world vertical, deg, instead of on the DCM error (sloped ground counts as well as a sole
    sinking at its edge); 0 = off."""
    cut_capture: bool = False
    """With ``cut_swing_error`` or ``cut_sole_tilt_deg``: a capture step. The reference restarts from
    the measured CoM and DCM (``cut_swing``'s ``anchor``) and the foot lands where that plan needs no
    new VRP transient (``WalkingReference.capture_foothold``), sideways no closer than ``MIN_SOLE_GAP``
    to the stance foot's sole (:func:`capture_target`); else the plain cut (:func:`cut_swing_target`)."""
    tilt_reflex_deg: float = 0.0
    """Step towards a leaning torso: beyond this tilt (deg) the ``t_ss`` action is -1 and the foothold
    moves by ``com_height`` times the horizontal part of the torso's z axis (:func:`tilt_reflex_action`);
    below it, the action is zero. 0 = off."""
    arm_reflex: tuple[float, float] = (0.0, 0.0)
    """``(K_p, K_d)`` of the arm reflex (``toro_gym.rules.arm_reflex``), N m/rad and N m s/rad; (0, 0)
    = off. Each arm's shoulder (pitch and roll) is given the torque ``A = K_p theta + K_d omega`` about
    the horizontal (``theta`` the torso's tilt as a rotation vector, ``omega`` its angular velocity,
    world, true state), so the torso gets ``-2 A``: angular momentum handed to the arms (and their mass
    moved against the lean) while the feet cannot give the torque. It enters through the arms' posture
    references, so the posture spring takes part (``arm_stiffness``)."""
    arm_reflex_deadzone_deg: float = 0.0
    """Torso tilt below which the arm reflex does nothing, deg; it ramps in up to twice this."""
    arm_stiffness: float | None = None
    """The arms' spring about their standing pose, N m/rad (``toro_gym.rules.arm_reflex_references``);
    None: the WBC's ``k_pose`` (100), against which the reflex torque is a posture offset that the arm
    reaches in 0.1-0.2 s, after which the torque is gone. A softer spring lets the torque last."""

_WIDE = {"step_range_x": 0.2, "step_range_y": 0.06}
"""The env's widest foothold ranges on the course (forward; sideways, the soles 2 cm apart)."""
_QUICK = {"timing_range": 0.5}
"""Single support down to 0.45 s on the course (0.9 s nominal)."""
_REFLEX = {**_WIDE, **_QUICK, "retime_swing": True}
_TORQUE_PRIORITY = {"wbc.qp.q_c": (1e3, 1e3, 1e3, 1e4, 1e4, 1e4)}
"""Contact-QP weights of the CoM wrench with its torque rows 10 x the default."""
MIN_SOLE_GAP = 0.02
"""Sideways gap kept between the soles by a capture step, m (the env's step_range_y bound keeps the same)."""
IMPULSE_EDGES_NS = (10.0, 12.0, 14.0)
"""Bin edges of ``falls_by_impulse``, N s (the course's pushes: 8-16 N s, 40-80 N for 0.2 s)."""
CUT_LANDING_S = 0.25
"""How soon a cut swing lands, s (``cut_swing_error``)."""
_ARM: dict[str, Any] = {"arm_reflex": (400.0, 100.0), "arm_reflex_deadzone_deg": 3.0, "arm_stiffness": 10.0}
"""The arm reflex of ``arm_torque_dz3`` (``ArmReflexConfig``'s defaults, the env's ``arm`` = 1)."""
_ARM_X2 = {**_ARM, "arm_reflex": (800.0, 200.0)}
"""``_ARM`` with both gains doubled."""

VARIANTS: dict[str, Variant] = {
    "baseline": Variant("the course as registered, zero action"),
    "no_pushes": Variant("no torso pushes", challenge={"push_force": 0.0}),
    "no_sensor_noise": Variant("no sensor noise", challenge={"sensor_noise": 0.0}),
    "no_model_mismatch": Variant("exact link masses and friction",
                                 challenge={"mass_scale": 0.0, "friction_scale": 0.0}),
    "stiff_grass": Variant("grass contact time constant 0.02 s (MuJoCo's default) instead of 0.1 s",
                           config={"terrain.grass_timeconst": 0.02}),
    "grass_friction_1": Variant("grass friction 1.0 instead of 0.5", config={"terrain.grass_friction": 1.0}),
    "cop_margin_3cm": Variant("contact QP CoP margin 3 cm instead of 1 cm",
                              config={"wbc.qp.cop_margin": 0.03}),
    "stance_damping_x4": Variant("stance-foot rotational damping 60 instead of 15 N m s/rad",
                                 config={"wbc.d_stab_rot": 60.0}),
    "dcm_gain_x1.5": Variant("DCM gain k_xi 4.5 instead of 3 1/s", config={"wbc.k_xi": (4.5, 4.5, 4.5)}),
    "waist_gains_x0.5": Variant("waist stiffness and damping halved",
                                config={"wbc.k_waist": (300.0, 300.0, 150.0),
                                        "wbc.d_waist": (30.0, 30.0, 15.0)}),
    "waist_gains_x2": Variant("waist stiffness and damping doubled",
                              config={"wbc.k_waist": (1200.0, 1200.0, 600.0),
                                      "wbc.d_waist": (120.0, 120.0, 60.0)}),
    "stance_damping_rot_x0.5": Variant("stance-foot rotational damping 7.5 instead of 15 N m s/rad",
                                       config={"wbc.d_stab_rot": 7.5}),
    "stance_damping_rot_x2": Variant("stance-foot rotational damping 30 instead of 15 N m s/rad",
                                     config={"wbc.d_stab_rot": 30.0}),
    "stance_damping_lin_x0.5": Variant("stance-foot translational damping 150 instead of 300 N s/m",
                                       config={"wbc.d_stab_lin": 150.0}),
    "stance_damping_lin_x2": Variant("stance-foot translational damping 600 instead of 300 N s/m",
                                     config={"wbc.d_stab_lin": 600.0}),
    "stance_damping_0": Variant("no stance-foot stabilization (damping 0 instead of 300 N s/m, 15 N m s/rad)",
                                config={"wbc.stabilization": False}),
    "cop_margin_0": Variant("contact QP CoP margin 0 instead of 1 cm (the whole sole)",
                            config={"wbc.qp.cop_margin": 0.0}),
    "torque_priority_x10": Variant("contact-QP weight of the CoM wrench's torque rows 1e4 instead of 1e3",
                                   config=_TORQUE_PRIORITY),
    "torque_priority_k1_wide": Variant("torque_priority_x10 and dcm_foothold_k1_wide: the torso held "
                                       "upright, the DCM error caught by stepping", env=_WIDE,
                                       dcm_foothold_gain=1.0, config=_TORQUE_PRIORITY),
    "torque_priority_capture_k0.5_wide": Variant("torque_priority_x10 and capture_k0.5_wide", env=_WIDE,
                                                 dcm_foothold_gain=0.5, dcm_foothold_predict=True,
                                                 config=_TORQUE_PRIORITY),
    "t_ss_minus30": Variant("single support 30 % shorter (action t_ss = -1)", action={"t_ss": -1.0}),
    "t_ss_plus30": Variant("single support 30 % longer (action t_ss = +1)", action={"t_ss": 1.0}),
    "w_cop_x10": Variant("MPC CoP weight x 10 (action w_cop = +1)", action={"w_cop": 1.0}),
    "w_angmom_x10": Variant("MPC angular-momentum weight x 10 (action w_angmom = +1)",
                            action={"w_angmom": 1.0}),
    "dcm_foothold_k1": Variant("footholds moved by the DCM error (rule, K = 1)", dcm_foothold_gain=1.0),
    "dcm_foothold_k1_wide": Variant("footholds moved by the DCM error (K = 1), ranges 0.2 m / 0.06 m",
                                    env=_WIDE, dcm_foothold_gain=1.0),
    "capture_k1_wide": Variant("footholds moved by the DCM error predicted to touchdown (K = 1), ranges "
                               "0.2 m / 0.06 m", env=_WIDE, dcm_foothold_gain=1.0, dcm_foothold_predict=True),
    "capture_k0.5_wide": Variant("the same with K = 0.5", env=_WIDE, dcm_foothold_gain=0.5,
                                 dcm_foothold_predict=True),
    "quick_k1_wide": Variant("dcm_foothold_k1_wide, and single support down to 0.45 s with the DCM error "
                             "(-1 at 3 cm), from the next step on", env={**_WIDE, **_QUICK},
                             dcm_foothold_gain=1.0, dcm_timing_scale=0.03),
    "reflex_k1_wide": Variant("quick_k1_wide, and the swing in the air re-timed too (retime_swing)",
                              env=_REFLEX, dcm_foothold_gain=1.0, dcm_timing_scale=0.03),
    "reflex_dz4_k1_wide": Variant("reflex_k1_wide with a dead zone: the timing rule acts beyond a 4 cm "
                                  "DCM error (-1 at 6 cm)", env=_REFLEX, dcm_foothold_gain=1.0,
                                  dcm_timing_scale=0.02, dcm_timing_deadzone=0.04),
    "tilt_reflex_10": Variant("beyond 10 deg of torso tilt: the swing in the air cut short (t_ss = -1, "
                              "retime_swing) and the footholds moved towards the lean; else zero",
                              env=_REFLEX, tilt_reflex_deg=10.0),
    "tilt_step_10": Variant("tilt_reflex_10 without re-timing the swing in the air", env={**_WIDE, **_QUICK},
                            tilt_reflex_deg=10.0),
    "inward_reflex_k1_wide": Variant("dcm_foothold_k1_wide, and in single support the swing in the air cut "
                                     "short by the DCM error towards the swing foot beyond 2 cm (-1 at 4 cm, "
                                     "retime_swing)", env=_REFLEX, dcm_foothold_gain=1.0,
                                     dcm_timing_scale=0.02, dcm_timing_deadzone=0.02, inward_timing=True),
    "inward_quick_k1_wide": Variant("inward_reflex_k1_wide without re-timing the swing in the air (the next "
                                    "steps only)", env={**_WIDE, **_QUICK}, dcm_foothold_gain=1.0,
                                    dcm_timing_scale=0.02, dcm_timing_deadzone=0.02, inward_timing=True),
    "cut_inward": Variant("the swing foot put down the short way within 0.25 s once the DCM error "
                          "towards it exceeds 2 cm, at its x and planned y plus the error",
                          cut_swing_error=0.02),
    "cut_inward_k1_wide": Variant("cut_inward with the DCM foothold rule (K = 1, ranges 0.2 m / 0.06 m)",
                                  env=_WIDE, dcm_foothold_gain=1.0, cut_swing_error=0.02),
    "capture_cut": Variant("cut_inward as a capture step: the reference restarted from the measured CoM and "
                           "DCM, the foot put down where that plan needs no VRP transient (the soles 2 cm "
                           "apart at least)", cut_swing_error=0.02, cut_capture=True),
    "capture_cut_4cm": Variant("capture_cut once the DCM error towards the swing foot exceeds 4 cm",
                               cut_swing_error=0.04, cut_capture=True),
    "capture_cut_sole_5": Variant("a capture step (as capture_cut) once the stance sole tilts more than "
                                  "5 deg", cut_sole_tilt_deg=5.0, cut_capture=True),
    "capture_cut_sole_8": Variant("the same beyond 8 deg", cut_sole_tilt_deg=8.0, cut_capture=True),
    "capture_cut_4cm_k1_wide": Variant("capture_cut_4cm with the DCM foothold rule (K = 1, ranges 0.2 m / "
                                       "0.06 m)", env=_WIDE, dcm_foothold_gain=1.0, cut_swing_error=0.04,
                                       cut_capture=True),
    "arm_reflex": Variant("arm reflex: the shoulders' posture references move to torque the arms about the "
                          "torso's tilt (K_p 400 N m/rad, K_d 100 N m s/rad), the reaction turning it back",
                          arm_reflex=(400.0, 100.0)),
    "arm_reflex_strong": Variant("arm_reflex with K_p 1000 N m/rad, K_d 300 N m s/rad, beyond 3 deg of tilt "
                                 "(full at 6 deg)", arm_reflex=(1000.0, 300.0), arm_reflex_deadzone_deg=3.0),
    "arm_reflex_k1_wide": Variant("arm_reflex with the DCM foothold rule (K = 1, ranges 0.2 m / 0.06 m)",
                                  env=_WIDE, dcm_foothold_gain=1.0, arm_reflex=(400.0, 100.0)),
    "arm_torque": Variant("arm_reflex with the arms' spring 10 instead of 100 N m/rad, so that the reflex "
                          "torque lasts", arm_reflex=(400.0, 100.0), arm_stiffness=10.0),
    "arm_soft": Variant("the arms' spring 10 instead of 100 N m/rad, no reflex (arm_torque's spring alone)",
                        arm_stiffness=10.0),
    "arm_torque_dz3": Variant("arm_torque beyond 3 deg of tilt (full at 6 deg)", **_ARM),
    "arm_torque_dz3_x2": Variant("arm_torque_dz3 with K_p 800 N m/rad, K_d 200 N m s/rad", **_ARM_X2),
    "arm_torque_dz3_kd200": Variant("arm_torque_dz3 with K_d 200 N m s/rad",
                                    **{**_ARM, "arm_reflex": (400.0, 200.0)}),
    "arm_torque_dz3_x4": Variant("arm_torque_dz3 with K_p 1600 N m/rad, K_d 400 N m s/rad",
                                 **{**_ARM, "arm_reflex": (1600.0, 400.0)}),
    "arm_torque_dz5_x2": Variant("arm_torque_dz3_x2 beyond 5 deg of tilt (full at 10 deg)",
                                 **{**_ARM_X2, "arm_reflex_deadzone_deg": 5.0}),
    "arm_torque_dz3_k1_wide": Variant("arm_torque_dz3 with the DCM foothold rule (K = 1, ranges 0.2 m / "
                                      "0.06 m)", env=_WIDE, dcm_foothold_gain=1.0, **_ARM),
    "arm_torque_dz3_x2_k1_wide": Variant("arm_torque_dz3_x2 with the DCM foothold rule (K = 1, ranges 0.2 m "
                                         "/ 0.06 m)", env=_WIDE, dcm_foothold_gain=1.0, **_ARM_X2),
    "arm_torque_dz2": Variant("arm_torque beyond 2 deg of tilt (full at 4 deg)",
                              **{**_ARM, "arm_reflex_deadzone_deg": 2.0}),
    "arm_torque_dz5": Variant("arm_torque beyond 5 deg of tilt (full at 10 deg)",
                              **{**_ARM, "arm_reflex_deadzone_deg": 5.0}),
    "reflex_timing_only": Variant("the swing in the air and the next ones shortened with the DCM error "
                                  "(-1 at 3 cm, retime_swing), footholds nominal",
                                  env={**_QUICK, "retime_swing": True}, dcm_timing_scale=0.03),
}
"""The variants ``--variants`` can name; the default runs all of them."""


def with_overrides(obj: Any, overrides: dict[str, Any], owner: str = "SimConfig") -> Any:
    """A copy of the (nested, frozen) dataclass ``obj`` with dotted-path fields replaced; an unknown
    name raises ``ValueError`` listing the valid ones at that level. The dataclasses validate values."""
    groups: dict[str, dict[str, Any]] = {}
    direct: dict[str, Any] = {}
    for path, value in overrides.items():
        head, _, rest = path.partition(".")
        names = [f.name for f in dataclasses.fields(obj)]
        if head not in names:
            raise ValueError(f"{owner}: unknown field {head!r} in {path!r}; valid: {names}")
        if rest:
            groups.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in groups.items():
        child = getattr(obj, head)
        if not dataclasses.is_dataclass(child):
            raise ValueError(f"{owner}.{head} is not a config object: {list(sub)} cannot be set inside it")
        direct[head] = with_overrides(child, sub, f"{owner}.{head}")
    return dataclasses.replace(obj, **direct)


def constant_action(v: Variant, names: tuple[str, ...]) -> np.ndarray:
    """The variant's constant action (zero where it names no component)."""
    action = np.zeros(len(names))
    for name, value in v.action.items():
        action[names.index(name)] = value
    return action


def dcm_foothold_action(dcm_err: np.ndarray, gain: float, step_range: np.ndarray, tau: float | None = None,
                        b: float = 1.0) -> np.ndarray:
    """The rule's (step_x, step_y) action: ``gain (xi - xi_ref)_xy``, times ``exp(tau / b)`` when ``tau``
    (s, the time to the next touchdown; ``b`` the DCM time constant, s) is given, in units of the env's
    ``step_range`` (m) and clipped to [-1, 1]. ``exp(tau / b)`` is how a DCM error grows while the VRP
    stays on its reference: paper eq. (3), ``v = xi - b xi_dot``, leaves ``d/dt (xi - xi_ref) = (xi -
    xi_ref) / b``."""
    scale = gain if tau is None else gain * math.exp(max(tau, 0.0) / b)
    return np.clip(scale * np.asarray(dcm_err[:2], dtype=float) / step_range, -1.0, 1.0)


def dcm_timing_action(dcm_err: np.ndarray, scale: float, deadzone: float = 0.0) -> float:
    """The rule's ``t_ss`` action: ``-clip((|(xi - xi_ref)_xy| - deadzone) / scale, 0, 1)``, in m. A large
    DCM error asks for the next touchdown sooner, whatever its direction: the foothold rule says where."""
    excess = math.hypot(float(dcm_err[0]), float(dcm_err[1])) - deadzone
    return -min(1.0, max(0.0, excess) / scale)


def latch_timing(held: float, ask: float | None, fresh: bool) -> float:
    """The timing rules' ``t_ss`` action: ``ask`` at the first env step of a single support (``fresh``);
    later in it the smaller of ``held`` and ``ask``, so a step asked to be cut short is not slowed
    back (with ``retime_swing`` every change of the action re-times the swing in the air); ``held``
    where ``ask`` is None (double support, or nothing asked), so the next single support starts with
    it."""
    if ask is None:
        return held
    return ask if fresh else min(held, ask)


def inward_error(dcm_err: np.ndarray, contact: tuple[bool, bool]) -> float:
    """The DCM error's sideways part towards the swing foot's side, m (world y; the course runs along
    +x), in single support (``contact`` = planned (left, right)); 0 in double support."""
    left, right = contact
    if left == right:
        return 0.0
    return float(dcm_err[1]) if right else -float(dcm_err[1])


def cut_swing_target(foot_xy: np.ndarray, planned_xy: np.ndarray, dcm_err: np.ndarray) -> np.ndarray:
    """Where a cut swing lands (world xy, m): the swing reference's current x (where the cut starts) and
    the step's planned y, both moved by the DCM error (the foothold rule with K = 1)."""
    return np.array([foot_xy[0], planned_xy[1]], dtype=float) + np.asarray(dcm_err[:2], dtype=float)


def capture_target(capture_xy: np.ndarray, stance_y: float, swing_foot: int) -> np.ndarray:
    """The capture foothold (world xy, m; the course runs along +x) moved sideways, if need be, to keep
    the soles ``MIN_SOLE_GAP`` apart: the left foot (``swing_foot`` = 0) no less than ``FOOT_WIDTH +
    MIN_SOLE_GAP`` left of the stance foot's centre ``stance_y``, the right one as far right."""
    xy = np.array(capture_xy, dtype=float)
    side = 1.0 if swing_foot == LEFT else -1.0
    if side * (xy[1] - stance_y) < FOOT_WIDTH + MIN_SOLE_GAP:
        xy[1] = stance_y + side * (FOOT_WIDTH + MIN_SOLE_GAP)
    return xy


def tilt_reflex_action(torso_z: np.ndarray, threshold_deg: float, com_height: float,
                       step_range: np.ndarray) -> tuple[float, np.ndarray]:
    """``(t_ss, (step_x, step_y))`` actions of the lean rule from the torso's z axis in the world frame:
    beyond ``threshold_deg`` of tilt, -1 and the foothold offset ``com_height * z_xy`` (m, where the
    lean would carry a point at that height) in units of ``step_range`` and clipped; else zeros."""
    z = np.asarray(torso_z, dtype=float)
    if z[2] > math.cos(math.radians(threshold_deg)):
        return 0.0, np.zeros(2)
    return -1.0, np.clip(com_height * z[:2] / step_range, -1.0, 1.0)


def push_class(force_xy: tuple[float, float], contact: tuple[bool, bool]) -> str:
    """``"<support>/<direction>"`` of a horizontal push (world frame, the course runs along +x) given the
    planned contact (left, right) at its onset: in single support ``forward``, ``backward``, ``outward``
    (towards the stance foot's side) or ``inward``, in double support ``forward``, ``backward`` or
    ``lateral``; the larger of the two components decides."""
    fx, fy = force_xy
    left, right = contact
    if left and right:
        if abs(fy) > abs(fx):
            return "double/lateral"
        return "double/forward" if fx > 0 else "double/backward"
    if abs(fy) > abs(fx):
        side = 1.0 if left else -1.0
        return "single/outward" if fy * side > 0 else "single/inward"
    return "single/forward" if fx > 0 else "single/backward"


def sign_test_p(b: int, c: int) -> float:
    """Exact two-sided sign test on ``b`` vs ``c`` discordant pairs (McNemar's exact test)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(b, c) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


# ---------------------------------------------------------------------------- episodes (worker side)
def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode of ``task["variant"]`` at ``task["seed"]`` (``seconds``: None = the id's 20 s)."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)
    from toro_gym.envs.vector import make_kwargs

    v = VARIANTS[task["variant"]]
    kw: dict[str, Any] = dict(v.env)
    if v.challenge:
        kw["challenge"] = dict(v.challenge)
    if task["seconds"] is not None:
        kw["episode_seconds"] = task["seconds"]
    arms = any(v.arm_reflex) or v.arm_stiffness is not None
    if arms:  # the env's arm reflex at gain 1 with the variant's gains
        kw.update(arm_reflex=True, arm_range=1.0)
    env = gym.make(ENV_ID, **make_kwargs(kw))
    u = env.unwrapped
    u.base_config = with_overrides(u.base_config, v.config)
    action = constant_action(v, u.action_names)
    if arms:
        k_pose = u.base_config.wbc.k_pose
        u.arm_config = ArmReflexConfig(k_p=v.arm_reflex[0], k_d=v.arm_reflex[1],
                                       deadzone_deg=v.arm_reflex_deadzone_deg,
                                       stiffness=k_pose if v.arm_stiffness is None else v.arm_stiffness)
        action[u.action_names.index("arm")] = 1.0
    foothold = slice(u.action_names.index("step_x"), u.action_names.index("step_y") + 1)
    i_tss = u.action_names.index("t_ss")
    _, info = env.reset(seed=task["seed"])
    loop = u.loop
    pushes = loop.cfg.pushes
    push_classes: list[str] = []
    cos_min = 1.0  # the torso z axis against the vertical, smallest over the env steps
    cut: set[int] = set()  # steps whose swing was cut short
    held_step = -1  # the single support the timing rule's action was last set in
    done = False
    while not done:
        t = loop.t
        while len(push_classes) < len(pushes) and pushes[len(push_classes)].t <= t:
            push_classes.append(push_class(pushes[len(push_classes)].force, tuple(loop.state.plan.contact)))
        err = info["dcm"] - info["dcm_ref"]
        contact = tuple(loop.state.plan.contact)
        single = contact[0] != contact[1]
        towards = inward_error(err, contact)
        if v.dcm_foothold_gain:
            tau = None
            if v.dcm_foothold_predict:
                tau = next((st.touchdown - t for st in loop.state.steps if st.touchdown > t), 0.0)
            action[foothold] = dcm_foothold_action(err, v.dcm_foothold_gain, u.step_range, tau, loop.state.b)
        ask: float | None = None  # the timing rule's t_ss action this step (None: nothing to say)
        if v.dcm_timing_scale and (single or not v.inward_timing):
            rule_err = np.array([max(0.0, towards), 0.0]) if v.inward_timing else err
            ask = dcm_timing_action(rule_err, v.dcm_timing_scale, v.dcm_timing_deadzone)
        if v.cut_swing_error or v.cut_sole_tilt_deg:
            step = next((st for st in loop.state.steps if st.lift_off <= t < st.touchdown - CUT_LANDING_S),
                        None)
            if v.cut_sole_tilt_deg and step is not None:
                # the stance sole's z axis from the kinematics at the estimated base state
                trigger = tilt_deg(float(loop.state.feet_R[1 - step.foot][2, 2])) > v.cut_sole_tilt_deg
            else:
                trigger = towards > v.cut_swing_error
            if step is not None and step.index not in cut and trigger:
                anchor = None
                if v.cut_capture:
                    anchor = (tuple(map(float, info["com_pos"])), tuple(map(float, info["dcm"])))
                    capture = loop.state.capture_foothold(t + CUT_LANDING_S, anchor,
                                                          np.array(step.foothold[:2]))
                    target = capture_target(capture, step.stance[1], step.foot)
                else:
                    target = cut_swing_target(loop.state.plan.foot_pos[step.foot, :2],
                                              np.array(step.foothold[:2]), err)
                landing = Landing(t + CUT_LANDING_S, (float(target[0]), float(target[1])), anchor)
                loop.command(dataclasses.replace(loop.last_command, landing=landing))
                cut.add(step.index)
        if v.tilt_reflex_deg:
            torso_z = loop.state.R_torso[:, 2]
            ask, action[foothold] = tilt_reflex_action(torso_z, v.tilt_reflex_deg,
                                                       u.base_config.gait.com_height, u.step_range)
        if v.dcm_timing_scale or v.tilt_reflex_deg:
            fresh = single and loop.state.plan.step_index != held_step
            action[i_tss] = latch_timing(float(action[i_tss]), ask if single or fresh else None, fresh)
            if single:
                held_step = loop.state.plan.step_index
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        cos_min = min(cos_min, cos_tilt(loop.data.xmat[loop.torso_id]))
    t_end = loop.t
    x = float(loop.data.subtree_com[loop.pelvis_id][0])
    patch = loop.terrain_info.patch_at(x)
    env.close()
    return {"seed": task["seed"], "fell": bool(terminated), "termination_reason": info["termination_reason"],
            "sim_seconds": info["sim_time_s"], "distance_m": info["distance_m"], "patch": patch,
            "tilt_max_deg": tilt_deg(cos_min),
            "pushes": push_records(pushes, push_classes, bool(terminated), t_end)}


def run(variants: tuple[str, ...], episodes: int, seeds_from: int = 100, seconds: float | None = None,
        workers: int = 2) -> dict[str, Any]:
    """Every variant on the same seeds; returns the JSON dict (``baseline`` is always run)."""
    bad = sorted(set(variants) - set(VARIANTS))
    if bad:
        raise ValueError(f"fall_factors: unknown variant(s) {bad}; valid: {list(VARIANTS)}")
    if episodes < 1:
        raise ValueError(f"fall_factors: episodes = {episodes}: must be at least 1")
    names = ("baseline", *[v for v in variants if v != "baseline"])
    seeds = range(seeds_from, seeds_from + episodes)
    tasks = [dict(variant=v, seed=s, seconds=seconds) for v in names for s in seeds]
    results = map_episodes(run_episode, tasks, workers)
    by_variant = {v: [r for t, r in zip(tasks, results) if t["variant"] == v] for v in names}
    base_fell = [e["fell"] for e in by_variant["baseline"]]
    out: dict[str, Any] = {}
    for v, eps in by_variant.items():
        fell = [e["fell"] for e in eps]
        falls = sum(fell)
        survivor_tilt = [e["tilt_max_deg"] for e in eps if not e["fell"]]
        only_b = sum(b and not f for b, f in zip(base_fell, fell))
        only_v = sum(f and not b for b, f in zip(base_fell, fell))
        out[v] = {
            "doc": VARIANTS[v].doc,
            "fall_rate": falls / len(eps),
            "fall_rate_ci95": wilson_interval(falls, len(eps)),
            "falls": falls,
            "episodes": len(eps),
            "falls_by_patch": dict(Counter(e["patch"] for e in eps if e["fell"])),
            "falls_by_push": push_outcomes(eps),
            "falls_by_impulse": push_outcomes(eps, lambda p: impulse_bin(p["impulse_Ns"]),
                                              _IMPULSE_ORDER.index),
            "survivor_tilt_max_deg_median": float(np.median(survivor_tilt)) if survivor_tilt else None,
            "paired": {"only_baseline_fell": only_b, "only_variant_fell": only_v,
                       "both_fell": sum(b and f for b, f in zip(base_fell, fell)),
                       "p_value": sign_test_p(only_b, only_v)},
            "per_episode": eps,
        }
    return out


def push_records(pushes: tuple, classes: list[str], fell: bool, t_end: float) -> list[dict[str, Any]]:
    """One record per push that started (``classes[i]`` is push ``i``'s :func:`push_class`): onset ``t``
    (s), ``impulse_Ns``, ``class`` and ``fell``, true for the last push before a fall at ``t_end`` (s)."""
    starts = [p.t for p in pushes[: len(classes)]] + [math.inf]
    return [{"t": p.t, "impulse_Ns": math.hypot(*p.force) * p.duration, "class": c,
             "fell": fell and starts[i] <= t_end < starts[i + 1]}
            for i, (p, c) in enumerate(zip(pushes, classes))]


def impulse_bin(impulse: float) -> str:
    """The ``IMPULSE_EDGES_NS`` bin of a push's impulse (N s): ``"10-12"``, or ``"<10"`` / ``">=14"`` at the
    ends."""
    edges = IMPULSE_EDGES_NS
    if impulse < edges[0]:
        return f"<{edges[0]:g}"
    for lo, hi in zip(edges[:-1], edges[1:]):
        if impulse < hi:
            return f"{lo:g}-{hi:g}"
    return f">={edges[-1]:g}"


_IMPULSE_ORDER = [impulse_bin(x) for x in (-math.inf, *IMPULSE_EDGES_NS)]


def push_outcomes(episodes: list[dict[str, Any]], key: Callable[[dict], str] = lambda p: p["class"],
                  order: Callable[[str], Any] | None = None) -> dict[str, dict[str, int]]:
    """``{key: {"pushes", "falls"}}`` over the episodes' push records (by default the push class,
    :func:`push_class`), the keys sorted (by ``order`` of each, if given)."""
    pushes = [p for e in episodes for p in e["pushes"]]
    n = Counter(key(p) for p in pushes)
    falls = Counter(key(p) for p in pushes if p["fell"])
    return {g: {"pushes": n[g], "falls": falls[g]} for g in sorted(n, key=order)}


def markdown(result: dict[str, Any], meta: str) -> str:
    """The result as a markdown table."""
    lines = [meta, "", "| variant | change | falls | fall rate [95 % CI] | falls on grass / mattress | "
             "only baseline / only variant fell | sign-test p | survivors' max tilt, median [deg] |",
             "|---|---|---|---|---|---|---|---|"]
    for v, r in result.items():
        lo, hi = r["fall_rate_ci95"]
        fp, pr = r["falls_by_patch"], r["paired"]
        med = r["survivor_tilt_max_deg_median"]
        tilt = "–" if med is None else f"{med:.0f}"
        lines.append(f"| {v} | {r['doc']} | {r['falls']}/{r['episodes']} | {r['fall_rate']:.2f} "
                     f"[{lo:.2f}, {hi:.2f}] | {fp.get('grass', 0)} / {fp.get('mattress', 0)} | "
                     f"{pr['only_baseline_fell']} / "
                     f"{pr['only_variant_fell']} | {pr['p_value']:.2g} | {tilt} |")
    base = result.get("baseline")
    if base is not None and base["falls_by_push"]:
        lines += ["", "Baseline pushes by support phase and direction at onset (a fall before the next push "
                  "counts for the push):", "", "| push | pushes | falls | falls per push |",
                  "|---|---|---|---|"]
        for c, n in base["falls_by_push"].items():
            lines.append(f"| {c} | {n['pushes']} | {n['falls']} | {n['falls'] / n['pushes']:.2f} |")
        lines += ["", "Baseline pushes by impulse:", "",
                  "| impulse [N s] | pushes | falls | falls per push |", "|---|---|---|---|"]
        for c, n in base["falls_by_impulse"].items():
            lines.append(f"| {c} | {n['pushes']} | {n['falls']} | {n['falls'] / n['pushes']:.2f} |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.fall_factors", description=__doc__.splitlines()[0])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), metavar="NAME",
                   help=f"variants to run (baseline always runs); valid: {', '.join(VARIANTS)}")
    p.add_argument("--episodes", type=int, default=24, help="seeds per variant")
    p.add_argument("--seeds-from", type=int, default=100, help="first seed (100-199: the tuning seeds)")
    p.add_argument("--seconds", type=float, default=None, help="episode length, s (default: the id's 20 s)")
    p.add_argument("--workers", type=int, default=2, help="episode processes")
    p.add_argument("--json", type=Path, default=None, help="write the JSON here too")
    p.add_argument("--markdown", type=Path, default=None, help="write the markdown table here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = run(tuple(args.variants), args.episodes, args.seeds_from, args.seconds, args.workers)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    emit_json(result, args.json)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        meta = (f"`python -m studies.fall_factors --episodes {args.episodes} "
                f"--seeds-from {args.seeds_from}`: "
                f"{ENV_ID}, seeds {args.seeds_from}-{args.seeds_from + args.episodes - 1}.")
        args.markdown.write_text(markdown(result, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
