name: TWR with Maxon EC60 flat 48 V, LQR, hard 48 V
description: "The EV3 body with two Maxon EC60 flat motors (+0.55 kg), LQR clamped to 48 V."
plant:
  system: twr
  params: ev3
  motor: maxon-ec60-48v
model: A
controller:
  kind: lqr
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [20, 1, 1, 1, 5]
  R: [10, 10]
saturation:
  kind: hard
  vmax: 48
initial:
  pitch: 10
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 56.3
  source: thesis Table 6.5
