name: TWR EV3, freezing + EKF, Model A, soft 8.3 V
description: 'Soft input constraint with the thesis''s EKF for it (A.6.12): the filter on
  [x1..x4, x6] driven by the controller''s w, its estimated pitch in the feedback.'
plant:
  system: twr
  params: ev3
  motor: ev3-large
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
  vmax: 8.3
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
  max_angle_deg: 14.1
  source: thesis Table 6.1
