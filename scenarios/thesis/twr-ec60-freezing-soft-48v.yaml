name: TWR with Maxon EC60 flat 48 V, freezing, soft 48 V
description: Table 6.5, row 5.
plant:
  system: twr
  params: ev3
  motor: maxon-ec60-48v
model: A
controller:
  kind: freezing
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
  vmax: 48
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 88.0
  source: thesis Table 6.5
  twrctl_deg: 86.7
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|; cond(P) grows about as x6^2). With on_solver_failure: stop in
    double precision the limit is where a step has no solution the acceptance rule accepts
    (control/acceptance.py accepts), 0.1 deg above it: 86.7 deg from the unperturbed start, from
    starts perturbed by 1e-12 relative and with 1 or 2 BLAS threads alike
    (analysis/soft_limits.py). The scipy-only reference path (solver: scipy) gives 86.3
    deg: from 86.4 deg scipy''s balanced QZ reordering fails after 0.02 s (x6 ~ 1.2e4 V) at
    states where the fast path''s certified solution has cond(P) ~ 3e13 (Cholesky lower
    bound 3e8). The thesis''s MATLAB solved in double precision (x6 up to 2.3e18, Fig.
    6.45); its limit, and the 1.8 deg its EKF costs, are not reproduced (twrctl''s EKF is
    the 4-state filter; issue 24, part 2). results/soft-limits/soft-limits.md gives the
    limit with on_solver_failure: hold.'
