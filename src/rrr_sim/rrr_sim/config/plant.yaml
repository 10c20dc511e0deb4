# Simulated RRR arm: the "laboratory robot" of docs/method.md §7. Loaded by rrr_sim.plant_config
# (PlantConfig.load()); a partial dict/file given to PlantConfig.from_dict/load is merged
# over this file, unknown keys are errors. SI units, radians. Angles called "true" are the
# plant's ground truth (the controller never sees them: it sees encoder readings).
#
# Angle conventions
#   motor angle  q_true[i]      : what encoder i measures (joint 1: the motor rotor)
#   link angle   q_link_true[i] : what the homing sensors and the tip see; equal to the motor
#                                 angle for joints 2 and 3, joint 1 differs by the column
#                                 twist (flexibility below).

Ts: 0.001                     # sample time [s] (1 kHz, docs/method.md §1.3)

robot:
  description: null           # robot.yaml path; null = rrr_kinematics' packaged file
  load: null                  # no_rod | rod | rod_payload; null = robot.yaml's `load`

# Every effect can be switched off. All off = the rigid true model (robot.yaml's geometry with
# the inertials of section truth) integrated with pinocchio's ABA under piecewise-constant
# torque (nothing else), start at initial.q or home. The truth itself is not an effect: it is
# the plant (truth deviations all 0 give robot.yaml's model exactly).
effects:
  gravity: true
  friction: true              # Coulomb with true sticking + viscous (values below)
  stribeck: true              # static friction f_s > f_c decaying with speed (needs friction)
  flexibility: true           # torsion of the base column: a ~28 Hz mode in joint 1
  delay: true                 # delay_samples of transport delay on the torque
  quantisation: true          # encoder counts of encoder.resolution
  random_start: true          # true start angles uniform in initial.q_min..q_max (per seed),
                              # and a random phase of the encoder's count edges
  saturation: true            # |tau| clipped at the motor limits
  disturbance: true           # seeded band-limited torque noise (+ encoder.noise if > 0)
  tip_sensor: true            # Measurement.tip_true (else None)
  cogging: true               # motor torque ripple of the motor angle (section cogging)

integration:
  # Per substep: one explicit step of `method` for the smooth dynamics (rigid body, gravity,
  # viscous friction, column spring/damper, torques), then the Coulomb/Stribeck friction as
  # a velocity-level impulse with exact sticking (projected Gauss-Seidel over the joints).
  # rk4 with 1 substep per 1 ms sample is the default: tests/unit/test_plant.py measures its
  # error against a 16-substep run and against scipy's solve_ivp (see the report there).
  method: rk4                 # rk4 | heun
  substeps: 1

# True friction of the plant, per joint: deliberately somewhat different from the model in
# robot.yaml (f_c 1.2/0.8/0.3, b 0.6/0.3/0.1), and with a Stribeck effect that a
# Coulomb + viscous model cannot capture:
#   sliding:  f = (f_c + (f_s - f_c) exp(-(qd/v_s)^2)) sign(qd) + b qd
#   sticking: qd = 0 exactly while the other torques stay within +-f_s
friction:
  f_c: [1.35, 0.72, 0.34]     # Coulomb [N·m]
  f_s: [1.90, 1.00, 0.46]     # static (breakaway) [N·m], >= f_c
  v_s: [0.04, 0.04, 0.05]     # Stribeck velocity [rad/s]
  b: [0.52, 0.34, 0.085]      # viscous [N·m·s/rad]

# Torsional flexibility of the base column (joint 1). mode `column`: the motor rotor and the
# column (motor_side_inertia about axis 1, taken out of link 1's true inertia, so that the
# rigid limit is exactly the plant's true rigid model, section truth) are joined to the shoulder by a torsion spring; the
# encoder, the motor torque and the joint-1 friction act on the motor side. The stiffness is
# set so that the free (motor torques zero), undamped torsion mode is at frequency_hz in
# posture reference_q with load reference_load, the damping so that this mode has
# damping_ratio (k = w^2 / Minv_tt, c = 2 zeta w / Minv_tt; with the defaults and the true
# inertials k = 2623 N·m/rad, c = 0.894 N·m·s/rad; robot.yaml's would give 2543, 0.867).
# Joint-1 FRF (torque -> encoder, rod, joints 2 and 3 free, true inertials): resonance
# 26.8 Hz stretched, 28.0 at reference_q, 27.8 folded, 30.6 at (q2, q3) = (45, 90) deg; with
# the upper arm vertical (q2 = +-90 deg) it couples with the free shoulder (lateral offset
# d2 + d3) and rises to 33-41 Hz, or 29-30 Hz if joints 2, 3 are held (Plant.linearize(
# locked=...)). The collocated anti-resonance below it: 10-18 Hz (upper arm within +-45 deg).
# mode `base`: the stator/base (base_inertia) on a torsion spring to the ground instead. The
# motor torque is internal to the arm, so this mode (with the motors free) does not move with
# the posture: kept to study, not the default.
flexibility:
  mode: column                # column | base
  frequency_hz: 28.0
  damping_ratio: 0.03
  reference_q: [0.0, 0.0, 1.5707963267948966]
  reference_load: rod
  motor_side_inertia: 0.11    # [kg·m²], mode column; < link 1's true inertia about its axis (0.144)
  base_inertia: 1.5           # [kg·m²], mode base

# Transport delay: the torque commanded at sample k (Plant.step at k) acts during
# [(k+d) Ts, (k+d+1) Ts), so it first changes the measured angle of sample k+d+1.
# The encoder itself is sampled without delay (Measurement.q at k is the angle at k Ts).
delay_samples: 2

# Incremental encoders: they read `offset` at power-up, whatever the true angle is; a count
# is `resolution` rad. Z-pulses (index) at the true motor angles z_phase[i] + n 2 pi/z_per_rev.
# z_phase is placed so that the Z-pulse just below each homing sensor is at home - delta:
#   delta = [0.0437, 0.0281, 0.0619] rad,  home = [0, -pi/2, 0] (robot.yaml)
#   homing Z-pulse true angles = [-0.0437, -1.5988963267948966, -0.0619]
# so homing (docs/method.md §5.3) ends at the home pose by moving +delta from that Z-pulse.
encoder:
  resolution: [1.0e-5, 1.0e-5, 1.0e-5]
  offset: [0.0, 0.0, 0.0]
  z_per_rev: 60
  z_phase: [-0.0437, -1.5988963267948966, -0.0619]
  noise: [0.0, 0.0, 0.0]      # std [rad] of white noise on the reading before quantisation
                              # (only with effects.disturbance)

# Homing sensors (docs/method.md §5.3): sensor i sees its link while the true link angle (mod 2 pi) is
# in [centre - width/2, centre + width/2]. Each window lies between two Z-pulses: its upper
# edge (where a link moving in the negative direction is detected) is half a Z-pulse pitch
# (pi/60 = 0.05236 rad) above the homing Z-pulse, its lower edge 0.02236 rad above it, so the
# next Z-pulse after detection, moving negative, is always the homing one. Upper edges:
# [0.008660, -1.546536, -0.009540]. Sensors 2 and 3 see their links only while link 1 is
# within link1_gate (full width [rad], centred on sensor 1's centre).
homing_sensor:
  centre: [-0.006340122440170119, -1.5615364492350665, -0.024540122440170113]
  width: [0.03, 0.03, 0.03]
  link1_gate: 0.1

# Power-up state: at rest, true link angles initial.q if given, else (effects.random_start)
# uniform in [q_min, q_max] per seed, else robot.yaml's home. The default ranges lie above
# each sensor (homing moves in the negative direction) and inside the static-friction band
# of the hanging links 2 and 3, so the arm stays put with the motors off: over the whole box
# |cogging - gravity| <= 0.91 f_s per joint with the true (truth) inertials; q2 stays within
# 35 mrad of hanging (the true link 2 and 3 are heavier than robot.yaml's: above -1.535 the
# true gravity torque alone exceeds f_s2 = 1.0 N·m; tests/unit/test_plant_truth.py checks it).
initial:
  q: null
  q_min: [0.05, -1.5408, 0.0]
  q_max: [0.80, -1.535, 0.06]

saturation:
  tau_max: null               # [N·m] per joint; null = robot.yaml tau_max (60, 30, 15)

# Band-limited torque noise added to the motor torques (not reported in Measurement.tau):
# first-order low-pass filtered white noise, stationary std torque_std, -3 dB at bandwidth_hz.
disturbance:
  torque_std: [0.03, 0.02, 0.008]
  bandwidth_hz: 30.0

# True tip position: forward kinematics of the true link angles plus a quasi-static bending
# of the rod (link 3): the tip moves by -compliance * tau_3 along the direction in which a
# positive joint-3 rotation moves it (a cantilever: delta = M L^2 / (3 E I); steel rod of
# 1.22 kg, 0.415 m: d = 22 mm, EI = 2.3e3 N·m², 2.5e-5 m/(N·m)). tau_3 = applied motor torque.
tip_sensor:
  compliance: 2.5e-5          # [m/(N·m)]

# The plant's true inertials (docs/method.md §7.1): robot.yaml is the nominal model (CAD and
# datasheets, what the controller knows); the real arm differs from it. Each part of each link
# of robot.yaml deviates by fixed amounts (not random, so every run sees the same robot):
#   mass = mass * mass_factor                 com = com + com_shift [m] (link frame)
#   ixx, iyy, izz *= inertia_factor           ixy, ixz, iyz += inertia_products [kg·m²]
# (inertia about the part's com). Sizes of a CAD model's error: masses of weighed parts (rod,
# payload) within 1 %, of the others a few %; inertias 10-30 %; com offsets of mm to cm,
# including small lateral (y) offsets and products of inertia that are exactly zero in
# robot.yaml, so that base parameters such as my2, my3 and Ixz are nonzero only in truth.
# rrr_sim.truth.true_description checks that every true inertia stays physical (positive
# definite, triangle inequality). All factors 1 and shifts 0 give robot.yaml's model exactly.
# Only evaluation reads the truth (rrr_sim.truth); the plant's rigid body is built from it.
truth:
  link1:
    # column: cable loom and bolts (+3 %); motor-2 stator and connector off the axis move the
    # com 4 mm x, -3 mm y and 2 cm up; bearing housing and stator make the inertias 12-20 % larger
    column: {mass_factor: 1.03, com_shift: [0.004, -0.003, 0.02], inertia_factor: [1.15, 1.12, 1.20],
             inertia_products: [0.0, 0.0, 0.0]}
  link2:
    # beam: anodised, with bolts and the cable chain along one flank (+4 %, com 3 mm to +y);
    # the CAD's pockets and fillets are approximate: inertias +15-25 %, a small product ixz
    beam: {mass_factor: 1.04, com_shift: [0.006, 0.003, -0.004], inertia_factor: [1.25, 1.18, 1.20],
           inertia_products: [0.0, 0.0004, 0.0]}
    # motor3: stator heavier than the datasheet, plus encoder and connector (+6 %); the
    # connector on the side moves the com 5 mm to +y; winding and housing inertias +10-20 %
    motor3: {mass_factor: 1.06, com_shift: [-0.004, 0.005, 0.008], inertia_factor: [1.20, 1.20, 1.10],
             inertia_products: [0.0003, 0.0, 0.0]}
  link3:
    # hub: clamp bolts and the rotor's balance weights (+8 %), the clamp screw on one side
    # (com 2 mm to +y); a complex shape in CAD: inertias +25-30 %
    hub: {mass_factor: 1.08, com_shift: [0.003, 0.002, 0.004], inertia_factor: [1.30, 1.30, 1.25],
          inertia_products: [0.0, 0.0, 0.0]}
    # rod: weighed (+0.8 %: scale and paint); it sits 4 mm deeper in the clamp and 1.5 mm off
    # the clamp's centre line; a plain cylinder, inertias within 8 %
    rod: {mass_factor: 1.008, com_shift: [0.004, 0.0015, 0.0], inertia_factor: [1.08, 1.08, 1.08],
          inertia_products: [0.0, 0.0, 0.0]}
    # payload: weighed (-0.5 %); mounted 6 mm beyond the rod's end and 2-3 mm off its axis;
    # its own inertia is a guess (+30 %, negligible next to m r^2)
    payload: {mass_factor: 0.995, com_shift: [0.006, 0.002, 0.003], inertia_factor: [1.30, 1.30, 1.30],
              inertia_products: [0.0, 0.0, 0.0]}

# Cogging and torque ripple of the direct-drive motors (docs/method.md §7.2): a torque on the
# motor side, a function of the motor (encoder) angle theta_i of joint i (the rotor),
#   tau_cog_i = sum_h A_ih sin(n_ih theta_i + phase_ih),
#   A_ih = amplitude_fraction_i * tau_nominal_i * weights_ih / sum_h weights_ih,
# tau_nominal = robot.yaml's tau_max (60, 30, 15 N·m). amplitude_fraction is THE knob: the sum
# of the harmonic amplitudes (the largest possible ripple peak) as a fraction of the motor's
# nominal torque; weights only share it among the harmonics. It acts after saturation and
# delay (physics, not command: not in Measurement.tau), inside every integration stage.
# Orders per motor revolution: 2 from an elliptic air gap (stator bore / rotor out of round),
# p and 2 p from the drive's current-sensor offset (once per electrical period) and gain
# mismatch (twice per electrical period) of a motor with p pole pairs (joint 1: p = 8,
# joint 2: p = 6, joint 3: p = 4). Slot cogging proper (orders of the slot count, > 50) is
# skewed away in these motors and would lie far above the control bandwidth. No order 1: a
# once-per-revolution ripple on joint 2 would look like gravity to an identification. At the
# writing task's speeds (<= 2 rad/s) the highest order, 16, gives 16 * 2 / 2 pi = 5.1 Hz.
cogging:
  amplitude_fraction: [0.025, 0.03, 0.05]
  orders: [[2, 8, 16], [2, 6, 12], [2, 4, 8]]
  weights: [[0.3, 0.45, 0.25], [0.3, 0.45, 0.25], [0.3, 0.45, 0.25]]
  phase: [[0.4, 1.9, -2.3], [-1.1, 0.7, 2.6], [2.2, -0.5, 1.3]]
