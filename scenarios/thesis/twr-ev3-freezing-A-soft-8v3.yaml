name: TWR EV3, freezing Model A, soft 8.3 V
description: Soft input constraint, the 6-state augmented system (eq. 6.7-6.18, A.6.11).
plant:
  system: twr
  params: ev3
  motor: ev3-large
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
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 16.8
  source: thesis Table 6.1
  twrctl_deg: 14.8
  twrctl_hold_deg: 20.2
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|): cond(P) grows about as x6^2 (4e19 at 14.7 deg, 3e31 at 16.0
    deg). With on_solver_failure: stop (the thesis''s convention) in double precision (the
    thesis''s MATLAB''s) the limit is where a step''s CARE has no solution the acceptance
    rule accepts (control/acceptance.py accepts: the closed loop Hurwitz by 10 roundings of its
    eigenvalues): 14.8 deg, the same from starts perturbed by 1e-12 relative and with 1 or 2
    BLAS threads (analysis/soft_limits.py); at 14.9 deg neither the Newton rescue nor scipy
    gives an accepted solution at 0.0585 s (x6 = 1.4e7 V). With on_solver_failure: hold the
    robot decides: 20.2 deg (20.3 falls after 2.06 s); the hard constraint gives 20.9.
    The thesis''s MATLAB (lqr, double precision) went on to 16.8 deg; which solutions its
    lqr accepted there is not known. See results/soft-limits/.'
