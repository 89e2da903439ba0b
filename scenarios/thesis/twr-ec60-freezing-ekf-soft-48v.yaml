name: TWR with Maxon EC60 flat 48 V, freezing + EKF, soft 48 V
description: Table 6.5, row 6.
plant:
  system: twr
  params: ev3
  motor: maxon-ec60-48v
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
  twrctl_deg: 89.1
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|; cond(P) grows about as x6^2). In double precision only
    (controller.precision: double) the limit is 86.5 deg; twrctl solves and certifies the
    steps double cannot decide in extended precision, and the limit moves to 89.1 deg: at
    89.2 deg a step that no precision the engine offers certifies ends the run (see
    results/soft-limits/). The scipy-only reference path in double precision (solver: scipy,
    precision: double) gives 86.3 deg: from 86.4 deg scipy''s balanced QZ reordering fails
    after 0.02 s (x6 ~ 1.2e4 V) at states where the fast path''s certified solution has
    cond(P) ~ 3e13 (Cholesky lower bound 3e8) and scipy''s own unbalanced solve succeeds. The thesis''s MATLAB solved in
    double precision (x6 up to 2.3e18, Fig. 6.45).'
