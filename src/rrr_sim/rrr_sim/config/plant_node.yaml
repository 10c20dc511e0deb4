# ROS parameters of rrr_sim/plant_node (docs/interfaces.md). Every parameter is declared
# with a description; a bad value stops the node with a message naming it (exit code 2).
# The key /**/plant_node applies the file to a plant_node in any namespace.
/**/plant_node:
  ros__parameters:
    mode: lockstep            # lockstep (sim time on /clock) | realtime (1 kHz wall clock)
    seed: 0                   # seed of the plant's random effects
    plant_config: ""          # plant core YAML merged over rrr_sim's plant.yaml ("" = none)
    load: ""                  # load case override: "" | no_rod | rod | rod_payload
    disable_effects: []       # effects to switch off, e.g. [delay, disturbance]
    command_timeout: 3.0      # [s] wall: no /tau for the current sample -> zero torque (lock-step;
                              # above controller_node.reference_timeout: bringup checks; real time: 0.5)
    start_timeout: 0.0        # [s] wall to wait for the first command (0 = forever)
    max_samples: 0            # stop after this many steps (0 = run until shut down)
    publish_true_state: true  # /sim/joint_states_true, /sim/tip_true
    late_threshold: 0.0005    # [s] realtime: a tick this late past its slot counts as late
    status_period: 0.1        # [s] wall between /plant/status messages
    recorder_lag: 200         # [samples] lock-step: hold sample k until the trial runner has taken
                              # every stream up to k - 200 (/trial/recorded; 0 = never wait)
    recorder_timeout: 30.0    # [s] wall: hold that long at most, then go on (an error; the trial
                              # is incomplete): a recorder that vanished (a live one catches up)
