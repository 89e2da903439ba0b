name: TWR EV3 with +10% mass and height, freezing-ekf Model B, soft 8.3 V
description: 'Model uncertainty (thesis 6.5.3): the plant has M = 0.70 kg, H = 0.23 m; the controller
  is designed on the nominal EV3 parameters.'
plant:
  system: twr
  params:
    preset: ev3
    M: 0.7
    H: 0.23
  motor: ev3-large
model: B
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
  twrctl_deg: 12.7
  note: 'The soft constraint (see twr-ev3-freezing-A-soft-8v3.yaml): the CARE of the augmented
    6-state model grows ill-conditioned as |x6| passes Vmax (cond(P) about as x6^2). With
    on_solver_failure: stop in double precision the limit is where a step has no solution
    the acceptance rule accepts (control/care.py accepts), 0.1 deg above it: 12.7 deg from the
    unperturbed start, from starts perturbed by 1e-12 relative and with 1 or 2 BLAS threads
    alike (analysis/soft_limits.py). twrctl''s EKF here is the 4-state filter told phi(x6),
    not the thesis''s 5-state filter of A.6.12 (issue 24, part 2). The limit with
    on_solver_failure: hold and what ends its first failing run are in
    results/soft-limits/soft-limits.md.'
