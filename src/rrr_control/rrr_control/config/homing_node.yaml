# ROS parameters of rrr_control/homing_node (docs/method.md §5.3; rrr_control/homing.py explains the
# method). Every parameter is declared with a description; a bad value stops the node with
# a message naming it (exit code 2). The defaults in rrr_control.homing.HomingConfig are
# these values (tests/unit/test_homing.py keeps them equal). Vectors: joints 1, 2, 3.
# Figures quoted below: 20 seeds, random start anywhere on the circle, random encoder
# offsets, all plant effects on (bench/bench_homing.py).
/**/homing_node:
  ros__parameters:
    own_at_start: true        # own /tau from sample 0 (implicit schedule [0, 1]): a fresh
                              # graph homes by itself
    hold_pace: 0.001          # [s] lock-step: once done, hold at this wall pace per sample
                              # (real time, 1 kHz): an idle graph does not spin the CPU and
                              # the trial runner meets k0 = k_done + start_delay reproducibly
                              # (0: as fast as the loop; bringup sets 0 in real-time mode)
    handover_timeout: 2.0     # [s] lock-step: holding home 250 samples before a trial's k0,
                              # wait this long for the runner's schedule entry (the plant
                              # waits too); below plant_node.command_timeout (bringup checks)
    accel_std: [10.0, 10.0, 10.0]   # Kalman filter of qd (no input): unknown accel [rad/s²]
    # Load case. The values below are for the rod on link 3 (rod, rod_payload: 30 seeds
    # each homed). no_rod leaves joint 3 its bare rotor (1.2e-3 kg·m² instead of 0.071):
    # the rod gains are unstable with the delay and a breakaway runs away ~100 counts (the
    # Stribeck drop, 100 rad/s², within the reaction time), so no_rod takes joint 3's kp,
    # kd, kp_hold, kd_hold, ki_hold and pulse_amp from rrr_control.homing.NO_ROD_JOINT3
    # (25, 0.15, 30, 0.15, 300, 0.01: crossover ~150 rad/s, damping ~0.4, pulse mode).
    # Every graph of rrr_bringup (rrr-bringup, rrr-trial, rrr-identify, rrr-frf, rrr-learn,
    # ./run) sets '' to the load plant_node runs (rrr_bringup.graph_config.follow_load);
    # with ros2 run, set it yourself for no_rod.
    load: ""                  # "" | no_rod | rod | rod_payload

    # --- search phases (search_sensor, hold_sensor, search_z, hold_z) ---
    kp: [130.0, 130.0, 50.0]  # source values [N·m/rad]
    # The source's K_d = [2, 2, 0.7] gives damping ratios of ~0.16 (joint 1, J ≈ 0.29 kg·m²),
    # 0.14 (joint 2, 0.39) and 0.18 (joint 3, 0.07): every stop rang for about a second
    # (measured: hold_sensor 0.9 s, hold_z 1.0 s mean). Joint 1: critical damping (12).
    # Joints 2, 3 (ζ ≈ 0.55): their coupled mode has only ~0.03 kg·m² (D23 ≈ 0.12), and
    # with [14, 3.5] (ζ ≈ 1) it went unstable with one extra sample of delay plus a few
    # missed samples (a real-time loop that misses its slot); [8, 2] homes 8 seeds of 8
    # with 2 extra samples and 10 % missed. hold_sensor 0.53 s, hold_z 0.52 s mean.
    kd: [12.0, 8.0, 2.0]      # [N·m·s/rad]
    ki: [175.0, 275.0, 175.0] # source values [N·m/(rad·s)]
    # Faster than the source, as it recommends: a whole turn takes 3.1 s, the searches
    # (up to a turn of link 1, then up to a turn of links 2 and 3 together) 3.9 s mean,
    # 6.3 s max (1 rad/s: about 5.3 / 8.2 s). The stop overshoot (~0.1 rad) stays below the
    # 0.105 rad Z-pulse pitch, the sensor windows (0.03 rad) are crossed in >= 15 samples.
    search_speed: [2.0, 2.0, 2.0]   # [rad/s]
    # A speed step at the start of a search jerked links 2, 3 and, through the inertial
    # coupling (D12 ≈ 0.23 kg·m² at home), pushed link 1 off its sensor.
    search_accel: [10.0, 10.0, 10.0]   # [rad/s²]
    sequential: true          # links 2, 3 search once link 1 is at its sensor (their sensors
                              # are gated by link 1, ±0.05 rad): saves up to a turn
    # Gravity is not used to choose the directions of links 2, 3 (the source suggests it):
    # the hint, the sign of the holding torque, is ambiguous within the friction band
    # (±0.06 rad of hanging for link 2) and near the top; link 3's needs link 2 hanging at
    # its sensor first, which serialises the two searches. Shortest-way for link 2 alone
    # would save ~0.8 rad of the expected 4.2 rad of the parallel 2/3 search (~0.4 s at
    # 2 rad/s); a wrong guess costs a turn. Every search stays negative, as in docs/method.md §5.3.
    gate_tol: 0.01            # [rad] |e1| (and |qd1| < 0.1 rad/s) = link 1 at its sensor
    # Least integral rate of the soft search PID for stopped joints: its stiction deadband
    # (f_s/kp = 0.015 rad for joint 1) would otherwise need ~1 s of ki·e to cross.
    i_rate_search: [5.0, 5.0, 2.0]   # [N·m/s]
    # Relaxed search holds (source recommendation): only the latched Z-pulse angle matters.
    # hold_sensor must stay above the homing Z-pulse (0.022 rad below a sensor's lower
    # edge); hold_z only stops the arm, move_home starts where it stands.
    tol_search: 0.01          # [rad]
    tol_z: 0.03               # [rad]
    v_rest: 0.05              # [rad/s] ‖qd‖ of "at rest" in those holds
    settle_search: 20         # [samples]
    search_timeout: 20.0      # [s] > 6 turns at search_speed

    # --- geometry (robot calibration; rrr_sim's plant.yaml places its Z-pulses so) ---
    delta: [0.0437, 0.0281, 0.0619]   # δθ = home − homing Z-pulse angle [rad]
    home: [0.0, -1.5707963267948966, 0.0]   # docs/method.md §5.3 home pose (links hanging) [rad]
    encoder_resolution: [1.0e-5, 1.0e-5, 1.0e-5]   # encoder count [rad]

    # --- precision phases (move_home, hold_home, done) ---
    # Stiff PID: kp·e is still only 0.01 N·m per count (the integral does the fine work);
    # damping ratios ~0.6, 0.2, 0.2 by the diagonal inertias, kd of joints 2, 3 limited by
    # their coupled mode with extra delay as above ([15, 4]: 0 of 8 seeds with 2 extra
    # samples); stable with the 28 Hz mode.
    kp_hold: [1000.0, 1000.0, 400.0]     # [N·m/rad]
    kd_hold: [20.0, 8.0, 2.0]            # [N·m·s/rad]
    ki_hold: [10000.0, 10000.0, 4000.0]  # [N·m/(rad·s)] (while moving away / far)
    move_time: 0.5            # [s] cosine move z + δ (0.3 s: more lag at the end, +0.2 s hold)
    # ‖e‖ < 1e-5 rad (docs/method.md §5.3) on 1e-5-rad counts means zero counts on every joint; half a
    # count keeps a one-count error (9.99…e-6 after float rounding) out.
    tol: 5.0e-6               # [rad]
    # Hysteresis: zero counts for 0.1 s; the joints are then stuck (exactly at rest).
    settle_samples: 100
    hold_timeout: 10.0        # [s]
    # Stick-slip aware integral (hold_home, done). A ramp r past the breakaway moves a
    # joint ∝ r·t³ before the release acts (3 samples: the delay): measured 0.4-1.3 counts at
    # 2 N·m/s, up to 2 at 10 N·m/s, 1.5-6 at 50 N·m/s. Joint 3 (J ≈ 0.07) is the quickest.
    i_rate_min: [2.0, 2.0, 1.0]     # [N·m/s] toward a known breakaway: sub-count steps
    i_rate_fast: [10.0, 10.0, 5.0]  # [N·m/s] while that breakaway is unknown (crosses the
                                    # 2 f_s band in 0.1-0.4 s; jumps of 1-2 counts)
    stick_samples: 10         # [samples] without a count change = at rest (< 1e-3 rad/s)
    # Preload to the remembered breakaway torque minus this: covers the overestimate (the
    # count changes ~10-20 ms after the breakaway, at 2 N·m/s ≈ 0.03 N·m) and the torque
    # noise (std 0.03 / 0.02 / 0.008 N·m).
    preload_margin: [0.08, 0.05, 0.03]   # [N·m]
    release_ratio: 0.5        # release after half the error (1-2 counts: at the first count)
    # Until both breakaways are known the release drops this far below the breakaway
    # torque: about the model's Coulomb friction (robot.yaml 1.2 / 0.8 / 0.3), so the
    # integral lands near the load torque, below the kinetic friction of the plant.
    brake_drop: [1.2, 0.8, 0.3]   # [N·m]
    # Pulse mode per joint (0 = off): at rest near the target, hold at the brake level and
    # every stick_samples apply one sample at the breakaway torque + an adapted excess
    # (starting at this, ±half of it per pulse: less after a pulse that moved the joint,
    # more after one that did not). For a joint so light that a ramp's breakaway runs away
    # (no_rod's joint 3); the rod joints need ~0.7-2 N·m excess per count in one sample,
    # the ramp suits them.
    pulse_amp: [0.0, 0.0, 0.0]    # [N·m]
    release: true
    preload: true

    # --- limits ---
    tau_max: [60.0, 30.0, 15.0]   # motor limits (docs/method.md §2) [N·m]
    i_limit: [20.0, 25.0, 10.0]   # |integral| [N·m]: above the gravity torques (~16, 5)
