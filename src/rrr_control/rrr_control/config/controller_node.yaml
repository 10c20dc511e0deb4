# ROS parameters of rrr_control/controller_node (docs/architecture.md; behaviour in
# rrr_control/controller_core.py). Every parameter is declared with a description; a bad
# value stops the node with one line naming it (exit code 2).
# The key /**/controller_node applies the file to a controller_node in any namespace.
/**/controller_node:
  ros__parameters:
    feedback: pd                  # pd | hinf | torque_pd: when no /trial says otherwise (trial field: 0 PD,
                                  # 1 H-inf, 2 torque_pd)
    pd_kp: [1000.0, 1000.0, 1000.0]  # PD [1/s^2] (docs/method.md §5.1)
    pd_kd: [63.245553203367585, 63.245553203367585, 63.245553203367585]  # 2 sqrt(1000) [1/s]
    hinf_config: ""               # H-inf controllers YAML ("" = packaged rrr_control/config/hinf.yaml)
    # torque_pd (identification trials, docs/method.md §5.5): tau = id_kp e + id_kd ed + tau_ff.
    # [] = designed per joint from the load's nominal inertia (rrr_control.torque_pd.design_gains):
    # J_i = min over (q2, q3) of 1/(D^-1)_ii, id_kp = J_i w_i^2, id_kd = 2 zeta J_i w_i,
    # w_i = max(2 pi id_bandwidth, sqrt(f_c,i / (0.02 rad J_i))) (friction held within 0.02 rad):
    #   no_rod      id_kp [141.4, 111.2, 15.0]  id_kd [6.30, 4.95, 0.187]
    #   rod         id_kp [147.1, 113.1, 32.3]  id_kd [6.55, 5.04, 1.44]
    #   rod_payload id_kp [148.2, 113.5, 46.5]  id_kd [6.61, 5.06, 2.07]
    # Closed on the plant's linearisation (base torsion mode, 2-sample delay, Kalman speed): stable at
    # every checked posture of every load, gain margin >= 3, delay margin >= 2 extra samples (worst:
    # home, hanging); docs/method.md §5.5.
    id_kp: []                     # [N·m/rad] per joint ([] = designed)
    id_kd: []                     # [N·m·s/rad] per joint ([] = designed)
    id_bandwidth: 5.0             # [Hz] design bandwidth where id_kp / id_kd are []
    id_damping: 0.7               # design damping ratio where id_kp / id_kd are []
    model_params: identified      # model of the computed torque: identified (packaged
                                  # rrr_control/config/model_identified_<load>.yaml) | nominal (robot.yaml's
                                  # values) | plant_truth (the simulated plant's truth: evaluation only) | a file
    pd_friction_speed: reference  # PD: the Coulomb term's sign(.) of reference (q̇_r: a friction feedforward) |
                                  # estimate (the Kalman speed); docs/method.md §5.1
    hinf_friction_speed: estimate # the same with H-inf feedback
    load: ""                      # load case of the arm: "" (robot.yaml's) | no_rod | rod | rod_payload; must be
                                  # plant_node's (rrr-bringup refuses a graph whose loads differ)
    accel_std: [10.0, 10.0, 10.0]           # Kalman: unknown joint acceleration std [rad/s^2]
    encoder_resolution: [1.0e-5, 1.0e-5, 1.0e-5]  # [rad] per count
    delay_samples: 2              # command -> measurement delay of the loop [samples]
    tau_max: []                   # [N·m] per joint ([] = robot.yaml's 60, 30, 15; above those: an error, exit 2)
    reference_timeout: 2.0        # [s] wall a sample waits for q_r[k], then the ref_timeout fault (/controller/status
                                  # "fault"; holds the last reference at rest). Must be above every upstream wait
                                  # (ik_node.seed_timeout + match_timeout) and below plant_node.command_timeout
                                  # (lock-step; bringup checks)
    status_period: 1.0            # [s] wall between /controller/status messages
