"""Test-suite settings shared by every test module."""

import os

from hypothesis import settings

# offscreen rendering (the video tests) on machines without a display, as scripts/setup.sh sets it
os.environ.setdefault("MUJOCO_GL", "egl")

# Property tests draw the same examples on every machine (CI included) and keep no example
# database between runs: a failure reproduces anywhere, and CI never meets a case that no
# developer run has met (quadprog's active-set loop can stall on rare degenerate problems).
settings.register_profile("toro_gym", derandomize=True, database=None)
settings.load_profile("toro_gym")
