"""Learning over repeated trials.

ROS-free cores:

- identification of the dynamic model's base parameters (docs/identification.md,
  docs/method.md §4.3): ``identification`` (batch adaptive law, its convergence condition,
  least squares, torque NRMSE), ``session`` (a folder per session, resumable),
  ``identify_config``, ``identify_data``, ``identify_report``;
- FRFs and the learning filters (docs/frf.md, docs/method.md §6.2-6.4): ``frf``
  (excitation, closed-loop PS/S/P, nominal FRFs), ``fit`` (nominal models), ``zpetc``
  (L), ``qdesign`` (Q), ``filters`` (the packaged filters);
- learning sessions (docs/learning.md, docs/method.md §6.1, §6.5): ``laws`` (the learning
  law and its divergence guard), ``learn_session`` (a folder per session, resumable),
  ``learning_signal``, ``learning_analysis``, ``learn_report``.

ROS plumbing: ``ilc_node`` (the ILC coordinator as a ROS node on a running graph) and
``cli`` (rrr-identify, rrr-frf, rrr-ilc-design, rrr-learn, rrr-main). Trial analysis lives
in rrr_bringup.analysis.
"""
