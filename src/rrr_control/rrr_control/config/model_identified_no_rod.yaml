note: 'Base parameters of load no_rod for controller_node.model_params = identified.
  Today these are robot.yaml''s nominal values (source: nominal): `rrr-identify --load
  no_rod --write-packaged` replaces this file with the estimate identified on the
  plant.'
load: no_rod
source: nominal
base_parameters:
  Izz1 + Iyy2 + 0.068561 m3 + 0.338 mz3 + Iyy3: 0.3643445999999999
  mx2 + 0.2 m3: 0.8400000000000001
  my2: 0.0
  Ixx2 - Iyy2 - 0.04 m3: -0.15800000000000008
  Ixy2: 0.0
  Ixz2 - 0.0338 m3 - 0.2 mz3: -0.10427999999999989
  Iyz2: 0.0
  Izz2 + 0.04 m3: 0.164
  mx3: 0.0
  my3: 0.0
  Ixx3 - Iyy3: 1.3010426069826053e-18
  Ixy3: 0.0
  Ixz3: 0.0
  Iyz3: 0.0
  Izz3: 0.0012
  fc1: 1.2
  fc2: 0.8
  fc3: 0.3
  b1: 0.6
  b2: 0.3
  b3: 0.1
