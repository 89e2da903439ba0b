name: TWR EV3, LQR, no saturation
description: "Fixed LQR gain designed on the linearised model (eq. 4.66)."
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: lqr
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [20, 1, 1, 1, 5]
  R: [10, 10]
saturation:
  kind: none
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 65.7
  source: thesis section 5.2 / 6.5.1
