"""Computed-torque control with PD or H-infinity feedback, state estimation, homing.

Also the identification trials' torque-level PD with feedforward (``torque_pd``,
docs/method.md §5.5); the identification itself is rrr_ilc's (rrr-identify,
docs/method.md §4.3)."""
