name: Cart-pole, freezing control
description: Appendix A.6.7, freezing (SDRE) on the SDC form eq. 4.10, Ts = 0.1 ms.
plant:
  system: cartpole
  params: thesis
model: SDC
controller:
  kind: freezing
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [1, 1, 100, 1]
  R: [0.01]
saturation:
  kind: none
initial:
  pitch: 30
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 80.5
  source: thesis section 6.4 (appendix A.6.7)
