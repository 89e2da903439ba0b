name: TWR EV3 with +10% mass and height, freezing-ekf Model A, soft 8.3 V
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
  kind: freezing-ekf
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
design:
  params: ev3
reference:
  max_angle_deg: 12.5
  source: thesis Table 6.6 (model uncertainty)
  twrctl_deg: 16.5
  note: 'The soft constraint (see twr-ev3-freezing-A-soft-8v3.yaml): the CARE of the augmented
    6-state model grows ill-conditioned as |x6| passes Vmax (cond(P) about as x6^2). twrctl
    solves and certifies the steps double precision cannot decide in extended precision; the
    limit is where a step no precision the engine offers certifies ends the run (0.1 deg
    above it). In double precision only (controller.precision: double) the limit is lower;
    results/soft-limits/soft-limits.md gives both, beside the thesis''s. The thesis''s MATLAB
    solved in double precision (x6 up to 2.3e18, Fig. 6.45).'
