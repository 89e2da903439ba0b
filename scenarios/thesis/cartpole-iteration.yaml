name: Cart-pole, iteration scheme (thesis script, forward-marching Riccati)
description: 'Appendix A.6.8: 40 LTV iterations along the previous iterate, F = I, Ts = 0.05
  ms; P marched forward from F as the thesis script does.'
plant:
  system: cartpole
  params: thesis
model: SDC
controller:
  kind: iteration
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q:
  - 1
  - 1
  - 100
  - 1
  R:
  - 0.01
  iteration:
    iterations: 40
    variant: forward
    F:
    - 1
    - 1
    - 1
    - 1
saturation:
  kind: none
initial:
  pitch: 60
simulation:
  dt: 5.0e-05
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 61.3
  source: thesis section 6.4 (appendix A.6.8)
  note: 'The verdicts are not monotone here: 60.0-60.9 deg are stabilised, 61.0-61.2 diverge
    (a late iterate leaves the bound), 61.3 is stabilised again and 61.4 diverges (tests/test_iteration.py).
    The thesis''s 61.3 is the top of that island; twrctl reports the largest angle below the
    first boundary, 60.9. The sweep range is narrowed to 55-65 deg to keep the test suite short
    (each run is 40 LTV iterations of 200,000 steps). The textbook variant (controller.iteration.variant:
    backward) stabilises up to 89.8 deg.'
  twrctl_deg: 60.9
sweep:
  lo: 55
  hi: 65
  tol: 0.1
  coarse_step: 5
