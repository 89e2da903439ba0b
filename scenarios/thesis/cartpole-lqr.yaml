name: Cart-pole, LQR (closed loop as the thesis script writes it)
description: >
  Appendix A.5.3. The gain uses P of the linear model (eq. 4.12) with the
  state-dependent B(x) of eq. 4.10 in the closed loop, (A(x) - B(x) R^-1 B(x)' P) x,
  Ts = 1 ms. Q44 = 1 (the OCR's 10 gives 38.7 deg).
plant:
  system: cartpole
  params: thesis
model: SDC
controller:
  kind: lqr
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [1, 1, 100, 1]
  R: [0.01]
  gain_input_matrix: sdc
saturation:
  kind: none
initial:
  pitch: 40
simulation:
  dt: 1.0e-3
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 42.9
  source: thesis section 6.4 (appendix A.5.3)
