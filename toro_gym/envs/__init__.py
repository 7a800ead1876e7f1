"""Gymnasium envs (importing this module imports MuJoCo and the controller; ``import toro_gym``
alone only registers the ids)."""

from toro_gym.envs.randomize import NOISE_PROFILE, ChallengeConfig
from toro_gym.envs.walk import ACTION_NAMES, OBS_FIELDS, REWARD_TERMS, WalkEnv, action_names

__all__ = ["ACTION_NAMES", "NOISE_PROFILE", "OBS_FIELDS", "REWARD_TERMS", "ChallengeConfig", "WalkEnv",
           "action_names"]
