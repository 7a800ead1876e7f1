"""Whole-body control (paper Sections III-IV) and the momentum MPC (seed notes)."""
