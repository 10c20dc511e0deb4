# The RRR node graph for rrr-bringup, rrr-trial --bringup, the main job (./run) and the
# integration tests (rrr_bringup.graph.Graph). Nodes start in this order (plant first),
# each as `.venv/bin/<exe> --ros-args --params-file <params_file> -p <name>:=<value> ...`;
# a `processes:` group runs as one rrr-container process, started where its last member
# is listed (below).
# params_file: package://<pkg>/config/<file> (that package's installed config, from any
# working directory: rrr_common.paths) or a path relative to this file. Override on the
# command line:
#   rrr-bringup --mode realtime --seed 3 --set controller_node.feedback=hinf
#   rrr-bringup --load rod_payload --model nominal   (--load: plant_node.load and
#   controller_node.load together; a graph whose two loads differ is refused)
# A node: name, exe (console script, default = name), params_file, params {name: value},
# wait (start once the nodes before it are on the ROS graph), nice (0-19, default 0),
# rt_priority (1-99: SCHED_FIFO priority of its process in real-time mode; 0 = none).
mode: lockstep            # lockstep (sim time, as fast as the loop runs) | realtime (1 kHz wall)
seed: 0                   # plant seed: random start angles, encoder offsets, disturbances
namespace: ""             # ROS namespace of the whole graph ("" = root)
mode_params: [plant_node.mode]   # where `mode` goes
seed_params: [plant_node.seed]   # where `seed` goes
mode_overrides:           # parameters set in one mode only (before --set overrides)
  realtime: [trajectory_node.pace=joint_states,    # no /clock in real time: pace by /joint_states
             homing_node.hold_pace=0.0,          # the plant keeps the time
             plant_node.command_timeout=0.5,     # hold the last command this long, then 0
             controller_node.reference_timeout=0.3,  # a late q_r cannot stop the plant
             ik_node.seed_timeout=0.1,           # ik's waits end before the controller's
             ik_node.match_timeout=0.1]          # (the order of rrr_common.waits: both modes)
startup_timeout: 60.0     # [s] wall for every node to appear on the ROS graph
startup_settle: 0.5       # [s] a node must then stay alive this long more
stop_grace: 5.0           # [s] after SIGINT before SIGKILL
processes:                # per mode, the nodes composed into one process by rrr-container (one
                          # loop, no context switch between them); a group starts where its last
                          # member is listed; --separate: none (docs/trials.md "Process layout")
  lockstep:               # the whole graph in one loop: about 1.4x the samples/s of the three
    loop: [plant_node, controller_node, homing_node, trajectory_node, ik_node]
  realtime:               # the reference nodes in processes of their own: their work stays off
    loop: [plant_node, controller_node, homing_node]   # the SCHED_FIFO loop's thread
nodes:                    # in this order; wait: true = start once the nodes before are up
  - name: plant_node
    params_file: package://rrr_sim/config/plant_node.yaml
    rt_priority: 50         # real-time mode: SCHED_FIFO 50 for its process (the loop); a
                            # machine that does not permit it runs it normally (a warning)
  - name: controller_node
    params_file: package://rrr_control/config/controller_node.yaml
  - name: trajectory_node
    params_file: package://rrr_trajectory/config/trajectory_node.yaml
  - name: ik_node
    params_file: package://rrr_kinematics/config/ik_node.yaml
  - name: homing_node
    params_file: package://rrr_control/config/homing_node.yaml
    wait: true              # start once the others are up: homing starts the clock
trial:                    # defaults of the trial runner (rrr-trial, the demo)
  start_delay: 500        # k0 = k_done + start_delay [samples] (docs/architecture.md)
  margin: 500             # hand back to homing at k0 + n + margin [samples]
  fault_timeout: 5.0      # [s] wall without /e progress that aborts a trial
