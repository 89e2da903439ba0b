name: EV3 robot - maximum initial pitch over motor torque constant and supply voltage
description: >
  Beyond the thesis: how far the hard-constrained freezing controller (Model A) can
  recover the EV3 robot when the motor's torque constant Kt and the supply voltage vary
  (back-EMF constant, resistance and inertia stay the EV3 motor's). Each cell is a full
  maximum-angle search; the 5 x 5 cells took 43 s on 2 cores.
base: bases/twr-ev3.yaml
set:
  controller.kind: freezing
  saturation.kind: hard
compute:
  kind: max_angle
axes:
  - name: Kt
    path: plant.motor.Kt
    range: "0.2:0.4:5n"
    unit: N m/A
  - name: supply
    path: saturation.vmax
    range: "6:12:5n"
    unit: V
