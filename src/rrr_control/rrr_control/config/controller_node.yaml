# ROS parameters of rrr_control/controller_node (docs/architecture.md; behaviour in
# rrr_control/controller_core.py). Every parameter is declared with a description; a bad
# value stops the node with one line naming it (exit code 2).
# The key /**/controller_node applies the file to a controller_node in any namespace.
/**/controller_node:
  ros__parameters:
    feedback: pd                  # pd | hinf: when no /trial says otherwise (trial field: 0 PD, 1 H-inf)
    pd_kp: [1000.0, 1000.0, 1000.0]  # PD [1/s^2] (docs/method.md §5.1)
    pd_kd: [63.245553203367585, 63.245553203367585, 63.245553203367585]  # 2 sqrt(1000) [1/s]
    hinf_config: ""               # H-inf controllers YAML ("" = packaged rrr_control/config/hinf.yaml)
    model_params: ""              # base-parameter YAML ("" = robot.yaml's physical values)
    load: ""                      # load case of the default model: "" (robot.yaml's) | no_rod | rod | rod_payload
    accel_std: [10.0, 10.0, 10.0]           # Kalman: unknown joint acceleration std [rad/s^2]
    encoder_resolution: [1.0e-5, 1.0e-5, 1.0e-5]  # [rad] per count
    delay_samples: 2              # command -> measurement delay of the loop [samples]
    tau_max: []                   # [N·m] per joint ([] = robot.yaml's 60, 30, 15; above those: an error, exit 2)
    reference_timeout: 2.0        # [s] wall a sample waits for q_r[k], then the ref_timeout fault (/controller/status
                                  # "fault"; holds the last reference at rest). Must be above every upstream wait
                                  # (ik_node.seed_timeout + match_timeout) and below plant_node.command_timeout
                                  # (lock-step; bringup checks)
    status_period: 1.0            # [s] wall between /controller/status messages
