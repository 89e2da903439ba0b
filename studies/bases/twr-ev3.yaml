name: TWR EV3, thesis base for the Chapter 6 tables
description: >
  The thesis's simulation set-up for the two-wheeled robot (appendix A.6.9/A.6.10):
  EV3 body (Table 4.1) and motor, Model A, Q = diag(20,1,1,1,5), R = 10 I2, explicit
  Euler at 1e-4 s for 10 s, thesis conventions, hard saturation at the EV3's 8.3 V.
  Studies override the controller, model, saturation, motor and parameters per cell.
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
sweep:
  lo: 0
  hi: 90
  tol: 0.1
  coarse_step: 5
