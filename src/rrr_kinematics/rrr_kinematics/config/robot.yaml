# Robot description of the RRR direct-drive arm: the one place for geometry and inertia.
# SI units, radians. Geometry: docs/method.md §2.2 (standard Denavit-Hartenberg, from the
# source's C code). Inertial values are not in the source (docs/method.md §4.1): the values below
# are chosen to be plausible for this geometry and these direct-drive motors, and so that
# gravity plus the writing task's peak torques stay inside the 60/30/15 N·m limits.
name: rrr_robot
dh:                      # row i: alpha_i [rad], a_i [m], d_i [m]; theta_i is joint i
  alpha: [1.5707963267948966, 0.0, 0.0]
  a: [0.0, 0.2, 0.415]
  d: [0.56, 0.169, 0.09]
joints: [joint1, joint2, joint3]   # waist, shoulder, elbow; unlimited range (slip rings)
tau_max: [60.0, 30.0, 15.0]        # nominal motor torques [N·m]
home: [0.0, -1.5707963267948966, 0.0]   # homing ends here (links hanging down; singular)
friction:                # tau_f = f_c sign(qd) + b qd, per joint (the model the controller uses)
  f_c: [1.2, 0.8, 0.3]   # Coulomb [N·m]
  b: [0.6, 0.3, 0.1]     # viscous [N·m·s/rad]
# Link inertials in the URDF link frame of each joint: origin on joint axis i, z along the
# axis, x along a_i (the DH frame i-1 rotated by theta_i). com [m], inertia about the com
# [kg·m²] as ixx, iyy, izz, ixy, ixz, iyz. Each link is a sum of parts; the load case
# selects which parts of link 3 are present.
links:
  link1:                 # waist: rotating column with motor-2 stator and bearing housing
    - {name: column, mass: 9.0, com: [0.0, 0.0, 0.35], inertia: [0.25, 0.25, 0.12, 0, 0, 0]}
  link2:                 # upper arm: aluminium beam plus the motor of joint 3 at the elbow
    - {name: beam, mass: 1.6, com: [0.10, 0.0, 0.06], inertia: [0.002, 0.008, 0.008, 0, 0, 0]}
    - {name: motor3, mass: 2.8, com: [0.20, 0.0, 0.12], inertia: [0.006, 0.006, 0.004, 0, 0, 0]}
  link3:                 # forearm: motor-3 rotor/clamp hub, the steel rod, the tip load
    - {name: hub, mass: 0.6, com: [0.0, 0.0, 0.06], inertia: [0.0008, 0.0008, 0.0012, 0, 0, 0], loads: [no_rod, rod, rod_payload]}
    - {name: rod, mass: 1.22, com: [0.2075, 0.0, 0.09], inertia: [0.00004, 0.0175, 0.0175, 0, 0, 0], loads: [rod, rod_payload]}
    - {name: payload, mass: 0.45, com: [0.415, 0.0, 0.09], inertia: [0.0001, 0.0001, 0.0001, 0, 0, 0], loads: [rod_payload]}
load: rod                # default load case: no_rod | rod | rod_payload
