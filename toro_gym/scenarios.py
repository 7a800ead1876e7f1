"""The paper's walking experiments as default closed-loop configurations, one per terrain.

``eval.rollout`` (without overrides) and the Gymnasium env both start from these, so a zero-action
env episode and a baseline rollout run the same controller on the same terrain.

| terrain  | step length | t_ss / t_ds | step height | from the paper |
|----------|-------------|-------------|-------------|----------------|
| flat     | 0.15 m      | 0.7 / 0.3 s | 0.05 m      | flat walking, 1 step/s |
| rough    | 0.15 m      | 0.9 / 0.3 s | 0.05 m      | (grass timing)         |
| gravel   | 0.15 m      | 0.9 / 0.3 s | 0.05 m      | (grass timing)         |
| grass    | 0.15 m      | 0.9 / 0.3 s | 0.05 m      | grass, no terrain knowledge |
| mattress | 0.10 m      | 1.2 / 0.8 s | 0.15 m      | gym mattress, stance-foot stabilization |
| mixed    | 0.15 m      | 0.9 / 0.3 s | 0.12 m      | the course chains all of them |

On the mattress and the mixed course the swing foot's horizontal motion ends at 70 % of the swing
(``GaitConfig.swing_horizontal_end``) so that it lands vertically: with the paper's single quintic
the toe arrives on a diagonal and catches the mattress's 8 cm edge (measured: the first step onto
the mattress lands 7 cm short and the robot falls). On the mixed course it also starts at 25 %
(``GaitConfig.swing_horizontal_start``), so that the foot rises half way before it moves: the
trailing foot lifts off a few cm behind a mattress patch's 8 cm edge, and with the single quintic
its toe hit the edge and the robot tripped forward (measured ad hoc, a loop over env.step on
``WalkMixed-v0`` seeds 100-115 with the 60 N challenge: 5 of the baseline's 6 falls in 20 s were at
a mattress edge; 6 of 6 such seeds then cross without the challenge, and the fall rate with it went
from 6 to 4 of 16).
"""

from __future__ import annotations

import dataclasses
import math

from toro_gym._validate import check_choice, check_range
from toro_gym.planning.footsteps import GaitConfig
from toro_gym.sim import SimConfig
from toro_gym.terrain import TERRAINS, TerrainConfig

GAITS: dict[str, dict[str, float]] = {
    "flat": dict(step_length=0.15, t_ss=0.7, t_ds=0.3, step_height=0.05),
    "rough": dict(step_length=0.15, t_ss=0.9, t_ds=0.3, step_height=0.05),
    "gravel": dict(step_length=0.15, t_ss=0.9, t_ds=0.3, step_height=0.05),
    "grass": dict(step_length=0.15, t_ss=0.9, t_ds=0.3, step_height=0.05),
    "mattress": dict(step_length=0.10, t_ss=1.2, t_ds=0.8, step_height=0.15, swing_horizontal_end=0.7),
    "mixed": dict(step_length=0.15, t_ss=0.9, t_ds=0.3, step_height=0.12, swing_horizontal_end=0.7,
                  swing_horizontal_start=0.25),
}

EXPERIMENTS: dict[str, tuple[str, dict[str, float]]] = {
    "edge_flat": ("flat", dict(step_length=0.55, t_ss=1.1, t_ds=0.4, com_height=0.88, edge_contacts=True,
                               n_steps=20)),
    "edge_grass": ("grass", dict(step_length=0.25, t_ss=1.2, t_ds=0.5, edge_contacts=True, n_steps=20)),
    "fastest_flat": ("flat", dict(step_length=0.39, t_ss=0.35, t_ds=0.1, edge_contacts=True, n_steps=20)),
    "fastest_grass": ("grass", dict(step_length=0.44, t_ss=0.7, t_ds=0.3, com_height=0.9, edge_contacts=True,
                                    n_steps=20)),
    "fastest_gravel": ("gravel", dict(step_length=0.28, t_ss=0.35, t_ds=0.1, edge_contacts=True, n_steps=20)),
    "fastest_mattress": ("mattress", dict(step_length=0.24, t_ss=1.2, t_ds=0.8, edge_contacts=True,
                                          n_steps=20)),
}
"""Named experiments beyond the terrains' defaults: ``name -> (terrain, GaitConfig overrides)``
(``eval.rollout --scenario NAME``). ``edge_flat``: the paper's edge-contact walk (Section V, Fig. 5a: 55 cm
steps at 1.1 / 0.4 s, 20 steps), at a CoM height of 0.88 m: the model's legs (0.84 m, hip to ankle) do
not reach a 55-cm step at 0.96 m (``toro_gym.sim.step_reach``: 0.40 m with edge contacts, 0.32 m
flat-footed) and at 0.90 m the front foot lands at the end of its reach and rolls (measured, docs/gaits.md).
``edge_grass``: the paper's grass walk with edge contacts (25 cm at 1.2 / 0.5 s). ``fastest_*``: the
fastest gait of ``eval.speed_table`` (seed 0) that walked its 20 steps on that terrain (docs/gaits.md)."""


def experiment(name: str) -> tuple[str, dict[str, float]]:
    """The terrain and gait overrides of the named experiment (``ValueError`` listing the names)."""
    check_choice("experiment", "name", name, tuple(EXPERIMENTS))
    terrain, gait = EXPERIMENTS[name]
    return terrain, dict(gait)


def plan_seconds(gait: GaitConfig) -> float:
    """How long a gait's plan lasts, standing start and end included, s."""
    walking = gait.n_steps * (gait.t_ss + gait.t_ds) - (gait.t_ds if gait.n_steps else 0.0)
    return gait.t_init + walking + gait.t_final


ON_FEATURE_S: dict[str, float] = {"mattress": 26.0}
"""When a terrain's experiment has the robot on its feature, s, for the terrains where that is not from
the start: the mattress experiment (0.10 m steps every 2 s) steps onto its mattress, 1 m ahead, after
about 21 s, and is on it at 26 s."""


def steps_to_fill(seconds: float, t_ss: float, t_ds: float, gait: GaitConfig | None = None) -> int:
    """Number of steps whose plan (initial and final double support included) fits ``seconds``."""
    g = gait or GaitConfig()
    return max(1, math.floor((seconds - g.t_init - g.t_final) / (t_ss + t_ds)))


def default_config(terrain: str, seconds: float, **gait_overrides: float) -> SimConfig:
    """The paper's experiment on ``terrain`` lasting ``seconds`` (walking fills the time), with
    ``GaitConfig`` fields overridden; ``com_height`` sets the controller's (``WBCConfig.com_height``)
    too."""
    check_choice("default_config", "terrain", terrain, TERRAINS)
    check_range("default_config", "seconds", seconds, 0.0, 3600.0, "s", lo_open=True)
    params = {**GAITS[terrain], **gait_overrides}
    base = SimConfig()
    n_steps = int(params.pop("n_steps", steps_to_fill(seconds, params["t_ss"], params["t_ds"])))
    # one CoM height for the plan's VRP and the controller's gain coupling (20)
    wbc = dataclasses.replace(base.wbc, com_height=params.pop("com_height", base.wbc.com_height))
    gait = GaitConfig(n_steps=n_steps, com_height=wbc.com_height, **params)
    return dataclasses.replace(base, terrain=TerrainConfig.default(terrain), gait=gait, wbc=wbc)
