name: TWR EV3 with +10% mass and height, lqg Model A, hard 8.3 V
description: 'Model uncertainty (thesis 6.5.3): the plant has M = 0.70 kg, H = 0.23 m; the controller
  is designed on the nominal EV3 parameters.'
plant:
  system: twr
  params:
    preset: ev3
    M: 0.7
    H: 0.23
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
  kind: hard
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
design:
  params: ev3
reference:
  max_angle_deg: 19.7
  source: thesis Table 6.6 (model uncertainty)
