"""Learning over repeated trials.

Built: identification of the dynamic model's base parameters (docs/identification.md,
docs/method.md §4.3): ``identification`` (batch adaptive law, its convergence condition,
least squares, torque NRMSE) and ``session`` (a folder per session, resumable).
Planned (docs/method.md §6): FRFs and nominal models, the ZPETC learning filter and the
robustness filter Q (issue #11), and the ILC node that runs learning sessions (issue #12).
Trial analysis lives in rrr_bringup.analysis.
"""
