name: TWR EV3, freezing control, Model A, hard 8.3 V
description: "Freezing on Model A with the voltage clamped to +-8.3 V."
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: freezing
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [20, 1, 1, 1, 5]
  R: [10, 10]
saturation:
  kind: hard
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 20.9
  source: thesis Table 6.1
