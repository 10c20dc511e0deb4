# rrr-identify: settings of an identification session (docs/identification.md, "Running a
# session"). The graph itself (plant, controller gains id_kp/id_kd, the exciting
# trajectory) comes from the bringup config; this file holds the learning law and the
# session. Every key is checked (unknown keys are errors).
session:
  trials: 6                 # trials per load (the goal: every significant base parameter
                            # within `tolerance` after at most 5)
  start_delay: 500          # [samples] k0 = k_done + start_delay (the runner's rule)
  margin: 500               # [samples] hand back to homing at k0 + n + margin
  fault_timeout: 40.0       # [s] wall without /e progress that aborts a trial (above the
                            # session's plant command_timeout, 30 s: rrr_ilc.cli.identify.SESSION_WAITS)
law:                        # batch-adaptive update (rrr_ilc.identification.BatchAdaptive)
  gain_rule: model          # K_r: model = gamma M_nominal^-1 (the nominal loop's response: about
                            # one Gauss-Newton step per trial), passive = gamma L_r^-1 (the
                            # guaranteed condition, slow with these soft gains); docs/identification.md
  gamma: 1.0                # gain factor of K_r
  beta: 3.0                 # weight of s(e) in dy = ed + beta s(e) [1/s]; passivity needs beta D < Kd
  a: 0.05                   # scale of the saturating s(e) = a tanh(e/a) [rad]
evaluation:                 # scoring, and the least-squares candidates' settings; the plant's
                            # truth is read only to score, never by an estimate
  significance: 0.01        # a base parameter is significant if its torque contribution on
                            # the exciting trajectory is >= this fraction of the joint's RMS torque
                            # (scored against the truth; WLS-prior holds the combinations that are
                            # not significant in the *nominal* model at their nominal values)
  tolerance: 0.02           # relative error a significant parameter must reach (scoring only)
  ls_stride: 5              # least squares (OLS, WLS, WLS-prior): every ls_stride-th sample of each trial
validation:
  trajectory: writing       # the task the three models are compared on (PD feedback)
