name: TWR EV3, freezing + EKF, Model A, no saturation
description: Freezing control with the Kalman gain re-solved for A4(x) at every step (A.6.10).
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
  kind: none
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 87.2
  source: thesis Table 6.6
