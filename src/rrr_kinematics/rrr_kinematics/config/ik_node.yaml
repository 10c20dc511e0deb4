# ROS parameters of rrr_kinematics/ik_node (docs: the node's module docstring).
# Every parameter is declared with a description; a bad value stops the node with one
# line naming it (exit code 2). /**/ik_node applies in any namespace.
/**/ik_node:
  ros__parameters:
    ik.elbow: auto            # auto (branch of the seed /q_r) | down | up
    ik.waist: auto            # auto | front | back
    margins.min_sin_q3: 0.05  # reject |sin q3| below this (keep <= trajectory_node's 0.2)
    margins.min_rho: 0.02     # [m] reject |rho| below this (keep <= trajectory_node's 0.05)
    margins.reach: 0.0        # [m] distance from the reach spheres (keep <= trajectory_node's)
    # Lock-step waits (docs/architecture.md "Timing"): a sample waits here at most
    # seed_timeout + match_timeout; keep both, and their sum, below
    # controller_node.reference_timeout (2.0 s), or the controller gives up first.
    seed_timeout: 0.5         # [s] wall: wait this long for the seed /q_r of a segment
    match_timeout: 0.5        # [s] wall: hold the first /q_r this long for q_r_subscribers
    q_r_subscribers: [controller_node]  # hold the first /q_r until these subscribe and match
    max_jump: 0.05            # [rad] warn if the first IK sample is this far from its seed
    queue_depth: 2000         # history depth of /p_r, /q_r (>= trajectory_node lead + margin)
