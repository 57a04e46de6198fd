# 60 s HIL benchmark scenario: smib-normal-load (+0.05 pu torque for 5 s) three times.
# pss hil --scenario benchmarks/hil60.yaml --no-lockstep [--realtime]
name: hil60
system: smib
operating_point: {P: 0.97, pf: 0.97}
duration_s: 60.0
events:
  - {t: 1.0, kind: torque_step, delta: 0.05}
  - {t: 6.0, kind: torque_step, delta: -0.05}
  - {t: 21.0, kind: torque_step, delta: 0.05}
  - {t: 26.0, kind: torque_step, delta: -0.05}
  - {t: 41.0, kind: torque_step, delta: 0.05}
  - {t: 46.0, kind: torque_step, delta: -0.05}
