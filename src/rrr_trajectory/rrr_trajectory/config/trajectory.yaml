# Default trajectory of a trial (docs/method.md §3): the packaged defaults of rrr_trajectory.make_plan.
# A config dict (or the ROS parameter file of the trajectory node) overrides any key; unknown
# keys are errors. SI units, radians. Every default plan is validated with the IK at 1 kHz.
type: writing            # circle | writing | exciting
startup:                 # docs/method.md §3.1
  t_joint: 0.5           # [s] joint-space move home -> q_start (quintic)
  t_line: 1.0            # [s] straight line forward(q_start) -> path start (cycloidal), T = 1 s
  # q_start: [q1, q2, q3]  # optional explicit start configuration (must be on the ik branch)
  start_offset: [0.0, 0.0, -0.05]   # [m] without q_start: q_start = IK(path start + offset)
ik:                      # branch of the inverse kinematics for the whole trial (docs/method.md §2.4)
  elbow: down            # down (sin q3 > 0) | up
  waist: front           # front (rho > 0) | back
margins:                 # distances the IK must keep from singularities / workspace boundary
  min_sin_q3: 0.2        # |sin q3| >= 0.2: q3 at least 11.5 deg from stretched/folded
  min_rho: 0.05          # [m] in-plane reach rho at least 5 cm from the joint-1 axis line
  reach: 0.02            # [m] |(rho, z - d1)| at least 2 cm inside a2+a3 and outside |a2-a3|
limits:                  # every 1 kHz sample must keep these
  pd_max: 1.5            # [m/s] tip speed
  pdd_max: 15.0          # [m/s^2] tip acceleration
  qd_max: [10.0, 10.0, 10.0]        # [rad/s] joint speeds
  qdd_max: [200.0, 200.0, 200.0]    # [rad/s^2] joint accelerations
circle:                  # docs/method.md §3.2: x = r cos(phi), y = y_c, z = A + r sin(phi)
  r: 0.1                 # [m]
  tf: 2.0                # [s] one circle
  k: 0.2                 # acceleration (and deceleration) fraction of tf, in (0, 0.5]
  A: 0.5                 # [m] height of the centre
  y_c: -0.45             # [m] the circle's plane
  n_circles: 3
  direction: ccw         # ccw | cw | alternate
writing:                 # docs/method.md §3.3
  text: RRR
  font: futural          # Hershey single-stroke font
  width: 0.6             # [m] ink width of the text
  x_c: 0.0               # [m] centre of the text in x
  y_c: -0.45             # [m] the writing plane
  z_c: 0.5               # [m] middle of the band between base line and cap line
  v_max: 1.0             # [m/s] tip speed limit of the time law
  a_max: 8.0             # [m/s^2] tip acceleration limit of the time law
  corner_angle: 1.0      # [rad] the tip stops at vertices turning more than this
  t_min: 0.0             # [s] shortest piece between two stops
exciting:                # docs/exciting_trajectory.md: joint-space Fourier series of identification
  file: ""               # its YAML ("" = the packaged rrr_trajectory/config/exciting.yaml)
  periods: 1             # periods of the series (10 s each), integer >= 1
  t_move: 4.0            # [s] joint-space move home -> the series' start posture (quintic)
  t_rest: 1.0            # [s] rest at the start posture before and after the periods
static:                  # a held posture (FRF measurements, docs/frf.md): joint space only
  q: [0.0, 0.0, 1.5707963267948966]   # [rad] the posture (each joint moved by the shortest way from home)
  t_move: 3.0            # [s] joint-space move home -> q (quintic; 3 s keeps a half turn below qd_max 2.5 rad/s)
  t_hold: 8.0            # [s] held at q (the excitation, if any, comes on /u_ilc)
