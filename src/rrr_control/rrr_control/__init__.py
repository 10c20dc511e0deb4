"""Computed-torque control with PD or H-infinity feedback, state estimation, homing, identification."""
