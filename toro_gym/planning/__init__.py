"""Walking reference generation (paper Section II): footsteps, DCM/VRP CoM reference, swing feet.

Pure numpy: nothing here imports gym or MuJoCo.
"""
