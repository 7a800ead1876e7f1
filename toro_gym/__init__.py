"""toro_gym: a DCM + passivity-based whole-body walking controller for a TORO-like humanoid in
MuJoCo, wrapped as Gymnasium environments whose actions are residuals on step timing and MPC
weights."""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from importlib.resources import files
from pathlib import Path

ASSETS_DIR: Path = Path(str(files("toro_gym.assets")))
"""Root of the shipped assets (robot MJCF, policies); valid in an installed package."""

ROBOT_XML: Path = ASSETS_DIR / "robot" / "toro.xml"
"""The TORO-like humanoid's MJCF: the one model MuJoCo and pinocchio both load."""

# ---------------------------------------------------------------------------- env registration
WALK_EPISODE_SECONDS = 20.0
"""Default simulated episode length of the walking envs, s."""
WALK_POLICY_DT = 0.02
"""Default env step, s: the momentum MPC's interval, so every action lands on an MPC solve."""
WALK_MAX_EPISODE_STEPS = round(WALK_EPISODE_SECONDS / WALK_POLICY_DT)
"""``TimeLimit`` of the ids (1000 steps = 20 s at 20 ms; ``WalkMattress-v0``: 2000); pass
``max_episode_steps`` to ``gym.make`` together with a different ``episode_seconds`` or ``policy_dt``."""

WALK_TERRAINS = ("flat", "rough", "gravel", "grass", "mattress", "mixed")
"""The ``terrain`` values of ``toro_gym/Walk-v0`` (``toro_gym.terrain.TERRAINS``)."""



def env_id(terrain: str) -> str:
    """The registered id of a terrain's env: ``"mixed"`` -> ``"toro_gym/WalkMixed-v0"``."""
    return f"toro_gym/Walk{terrain.capitalize()}-v0"


ENV_IDS: dict[str, dict] = {
    "toro_gym/Walk-v0": {},
    **{env_id(t): {"terrain": t} for t in WALK_TERRAINS},
}
"""Every registered id and its kwargs; ``WalkMixed-v0`` also turns the challenge on, and
``WalkMattress-v0`` lasts 40 s: at the mattress experiment's 0.05 m/s the robot reaches the
mattress (1 m ahead) after about 21 s."""
ENV_IDS[env_id("mixed")] = {"terrain": "mixed", "challenge": True}
ENV_IDS[env_id("mattress")] = {"terrain": "mattress", "episode_seconds": 40.0}
ENV_IDS["toro_gym/WalkPush-v0"] = {
    "terrain": "mixed", "challenge": {"push_force": 0.0}, "episode_seconds": 12.0, "w_fall": 20.0,
    "push_task": {"max_pushes": 3, "first_push": (3.0, 7.0), "gap": (1.5, 3.0)},
}
"""The push-recovery training task: 12-s episodes of the mixed course with its randomization but, in
place of its pushes, one to three 0.1-s pushes whose impulse follows a curriculum
(``WalkEnv(push_task=...)``), and a fall penalty of 20 (20 s of the alive reward)."""


def _register_envs() -> None:
    """Register every id once (lazy string entry point; registering again is a no-op)."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            seconds = kwargs.get("episode_seconds", WALK_EPISODE_SECONDS)
            register(
                id=env_id,
                entry_point="toro_gym.envs.walk:WalkEnv",
                max_episode_steps=round(seconds / WALK_POLICY_DT),
                kwargs=dict(kwargs),
            )


class _RegisterWhenGymnasiumLoads(importlib.abc.MetaPathFinder):
    """Registers the ids right after ``gymnasium`` is first imported, so that ``import toro_gym``
    (and ``import toro_gym.planning``, which runs this module) does not import gymnasium itself
    while ``gym.make("toro_gym/...")`` works in either import order."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; the real finders locate the package
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            exec_module = spec.loader.exec_module

            def exec_then_register(module):
                exec_module(module)
                _register_envs()

            spec.loader.exec_module = exec_then_register
        return spec


if "gymnasium" in sys.modules:
    _register_envs()
elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())

__all__ = ["ASSETS_DIR", "ENV_IDS", "ROBOT_XML", "WALK_TERRAINS", "env_id"]
