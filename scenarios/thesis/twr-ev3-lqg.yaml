name: TWR EV3, LQG, no saturation
description: LQR plus a Kalman filter (C = I4, Qk = I4, Rk = 0.2 I4); the estimated pitch replaces
  the measured one (A.5.7).
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: lqg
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
  max_angle_deg: 65.7
  source: thesis Table 6.6
