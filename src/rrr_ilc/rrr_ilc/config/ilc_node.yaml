# ROS parameters of rrr_ilc/ilc_node, the ILC coordinator on a running graph (the node's
# module docstring; docs/learning.md "ilc_node"). Every parameter is declared with its rule;
# a bad value stops the node with one line naming it (exit code 2). /**/ilc_node applies in
# any namespace.
/**/ilc_node:
  ros__parameters:
    session_dir: out/learn/ilc_node  # bags, u_NNN.npy, e_NNN.npy, manifest.json, report
    resume: false             # true: continue the session in session_dir (a trial cut
                              # short there is marked and never learnt from)
    trials: 10                # complete trials, as in the source
    repeat: 0                 # then K trials with the last u, no learning (K >= 2): the
                              # reproducible / non-reproducible floor in the report
    feedback: pd              # pd | hinf (the learning filters of that law)
    trajectory: writing       # writing | circle (set on trajectory_node if it differs)
    learn_from: joint         # joint: /e; tip: /sim/tip_true through J(q_r)^-1
    gain: 1.0                 # learning gain, (0, 1]
    guard_factor: 1.5         # error RMS above this times the best: back to the best u,
                              # half the gain
    settle: 0.8               # error RMS above this times the previous trial's: half the
                              # gain, down to 0.25 (0: off; docs/learning.md §3)
    filters: ""               # ilc_filters.yaml ("": rrr_ilc's config/ilc_filters.yaml)
    load: ""                  # "" (plant_node's) | no_rod | rod | rod_payload
    start_delay: 500          # [samples] k0 = homing done + start_delay
    fault_timeout: 40.0       # [s] wall without /e progress: the trial is aborted
    homing_timeout: 180.0     # [s] wall: wait this long for homing done
