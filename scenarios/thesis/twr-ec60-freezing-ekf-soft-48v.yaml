name: TWR with Maxon EC60 flat 48 V, freezing + EKF, soft 48 V
description: Table 6.5, row 6.
plant:
  system: twr
  params: ev3
  motor: maxon-ec60-48v
model: A
controller:
  kind: freezing-ekf
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q:
  - 20
  - 1
  - 1
  - 1
  - 5
  R:
  - 10
  - 10
saturation:
  kind: soft
  vmax: 48
estimator:
  form: thesis
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 86.2
  source: thesis Table 6.5
  note: 'The soft constraint with the thesis''s EKF for it (A.6.12, estimator.form: thesis);
    see docs/guide/thesis-numbers.md. The first failing angle, 86.3 deg, ends in controller
    failure at 0.16 s: x6 runs away behind the filter''s lag and the 6-state CARE has no
    solution.'
