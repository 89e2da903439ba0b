name: TWR EV3, freezing control, Model AB, no saturation
description: "Freezing on Model AB: Model A within 10 deg of upright, Model B outside."
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: AB
controller:
  kind: freezing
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
  max_angle_deg: 90
  source: thesis section 6.5.1
