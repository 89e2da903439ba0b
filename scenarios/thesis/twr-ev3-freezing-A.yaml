name: TWR EV3, freezing control, Model A, no saturation
description: "Thesis section 6.5.1 / Table 6.6 - maximum initial pitch 87.2 deg."
plant:
  system: twr          # twr | cartpole
  params: ev3          # preset; any field can be overridden
  motor: ev3-large     # ev3-large | maxon-ec60-48v | ...
model: A               # A | B | C | AB for the twr
controller:
  kind: freezing       # lqr | freezing
  on_solver_failure: stop  # the thesis's MATLAB ends where lqr fails
  Q: [20, 1, 1, 1, 5]  # diagonal, or a full matrix
  R: [10, 10]
saturation:
  kind: none           # none | hard
  vmax: 8.3            # volts; the motor's own limit if omitted
initial:
  pitch: 30            # degrees
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
reference:
  max_angle_deg: 87.2
  source: thesis section 6.5.1
