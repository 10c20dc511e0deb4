# ROS parameters of rrr_trajectory/trajectory_node (docs: the node's module docstring).
# Every parameter is declared with a description; a bad value, or a trajectory that
# leaves the workspace, stops the node with one line naming it (exit code 2).
# The key /**/trajectory_node applies the file to a trajectory_node in any namespace.
#
# Trajectory parameters: the keys of rrr_trajectory's packaged config/trajectory.yaml,
# flattened with dots, e.g. `type`, `circle.r`, `circle.n_circles`, `writing.text`,
# `startup.t_joint`, `startup.q_start`, `ik.elbow`, `margins.min_sin_q3`,
# `limits.pd_max`. Their defaults ARE that packaged file (the source of truth): set here
# only what a run must change, e.g.
#     type: circle
#     circle.n_circles: 1
/**/trajectory_node:
  ros__parameters:
    lead: 200                 # [samples] publish /p_r, /q_r at most this far ahead of the plant
    pace: clock               # clock (lock-step: /clock) | joint_states (real time: header k)
    p_r_subscribers: [ik_node]                    # hold a trial until these subscribe /p_r
    q_r_subscribers: [ik_node, controller_node]   # ... and these /q_r ([] = nobody)
    k0_max_ahead: 100000      # [samples] refuse a trial whose k0 is further ahead of the plant
    invalid_plan: exit        # exit (code 2 at start-up) | refuse (refuse every /trial, with the reason)
