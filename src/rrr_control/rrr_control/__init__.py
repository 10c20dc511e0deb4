"""Computed-torque control with PD or H-infinity feedback, state estimation, homing.

Identification of the model by repeated trials is planned (docs/method.md §4.3, issue #10)."""
