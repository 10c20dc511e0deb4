note: 'identified by rrr-identify --load rod (session out/id-all1/rod, trials 1-7,
  wls_prior estimate, chosen by the validation torque NRMSE); re-derive: rrr-identify
  --all-loads --write-packaged'
load: rod
base_parameters:
  Izz1 + Iyy2 + 0.068561 m3 + 0.338 mz3 + Iyy3: 0.6293137350910076
  mx2 + 0.2 m3: 1.1465792280511302
  my2: 0.0
  Ixx2 - Iyy2 - 0.04 m3: -0.22796686035410085
  Ixy2: 0.0
  Ixz2 - 0.0338 m3 - 0.2 mz3: -0.1791497334813049
  Iyz2: 0.0
  Izz2 + 0.04 m3: 0.3063279709767199
  mx3: 0.24349752741454045
  my3: 0.0
  Ixx3 - Iyy3: -0.09652391260856785
  Ixy3: 0.0
  Ixz3: -0.030517575657344774
  Iyz3: 0.0
  Izz3: 0.06074744527122572
  fc1: 1.313974292737156
  fc2: 0.4082098467627579
  fc3: 0.3153061705747706
  b1: 0.5531548061821173
  b2: 0.577292819541085
  b3: 0.08417876320431543
source: identified
