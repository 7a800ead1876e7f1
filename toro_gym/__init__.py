"""toro_gym: a DCM + passivity-based whole-body walking controller for a TORO-like humanoid in
MuJoCo, wrapped as Gymnasium environments whose actions are residuals on step timing and MPC
weights."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

ASSETS_DIR: Path = Path(str(files("toro_gym.assets")))
"""Root of the shipped assets (robot MJCF, policies); valid in an installed package."""

ROBOT_XML: Path = ASSETS_DIR / "robot" / "toro.xml"
"""The TORO-like humanoid's MJCF: the one model MuJoCo and pinocchio both load."""

__all__ = ["ASSETS_DIR", "ROBOT_XML"]
