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
  twrctl_deg: 17.9
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|): cond(P) grows about as x6^2 (4e19 at 14.7 deg, 3e31 at 16.0
    deg). In double precision only (controller.precision: double) every run above 14.6 deg
    ends in ''controller failure''; twrctl solves and certifies those steps in extended
    precision, and the limit moves to 17.9 deg: at 18.0 deg x6 reaches 8.8e28 V (cond(P)
    2e62), where the double-precision Newton correction of the extended solver no longer
    contracts and no precision the engine offers certifies a solution. The thesis''s MATLAB
    solved in double precision (x6 up to 2.3e18, Fig. 6.45); see results/soft-limits/.'
