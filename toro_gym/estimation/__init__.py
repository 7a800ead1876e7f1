"""State estimation: the momentum Kalman filter of the MPC notes."""
