note: 'Base parameters of load rod for controller_node.model_params = identified.
  Today these are robot.yaml''s nominal values (source: nominal): `rrr-identify --load
  rod --write-packaged` replaces this file with the estimate identified on the plant.'
load: rod
source: nominal
base_parameters:
  Izz1 + Iyy2 + 0.068561 m3 + 0.338 mz3 + Iyy3: 0.565012045
  mx2 + 0.2 m3: 1.0840000000000005
  my2: 0.0
  Ixx2 - Iyy2 - 0.04 m3: -0.20680000000000015
  Ixy2: 0.0
  Ixz2 - 0.0338 m3 - 0.2 mz3: -0.16747599999999965
  Iyz2: 0.0
  Izz2 + 0.04 m3: 0.2128000000000001
  mx3: 0.25315
  my3: 0.0
  Ixx3 - Iyy3: -0.06998862499999997
  Ixy3: 0.0
  Ixz3: -0.022783499999999998
  Iyz3: 0.0
  Izz3: 0.07122862499999999
  fc1: 1.2
  fc2: 0.8
  fc3: 0.3
  b1: 0.6
  b2: 0.3
  b3: 0.1
