note: 'Base parameters of load rod_payload for controller_node.model_params = identified.
  Today these are robot.yaml''s nominal values (source: nominal): `rrr-identify --load
  rod_payload --write-packaged` replaces this file with the estimate identified on
  the plant.'
load: rod_payload
source: nominal
base_parameters:
  Izz1 + Iyy2 + 0.068561 m3 + 0.338 mz3 + Iyy3: 0.6907997449999999
  mx2 + 0.2 m3: 1.1740000000000006
  my2: 0.0
  Ixx2 - Iyy2 - 0.04 m3: -0.22480000000000017
  Ixy2: 0.0
  Ixz2 - 0.0338 m3 - 0.2 mz3: -0.19078599999999957
  Iyz2: 0.0
  Izz2 + 0.04 m3: 0.23080000000000014
  mx3: 0.43989999999999996
  my3: 0.0
  Ixx3 - Iyy3: -0.14748987499999988
  Ixy3: 0.0
  Ixz3: -0.039591
  Iyz3: 0.0
  Izz3: 0.148829875
  fc1: 1.2
  fc2: 0.8
  fc3: 0.3
  b1: 0.6
  b2: 0.3
  b3: 0.1
