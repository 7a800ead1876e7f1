"""Test-suite settings shared by every test module."""

from hypothesis import settings

# Property tests draw the same examples on every machine (CI included) and keep no example
# database between runs: a failure reproduces anywhere, and CI never meets a case that no
# developer run has met (quadprog's active-set loop can stall on rare degenerate problems).
settings.register_profile("toro_gym", derandomize=True, database=None)
settings.load_profile("toro_gym")
