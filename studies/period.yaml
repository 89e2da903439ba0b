name: What the robot will do at the period it really holds - maximum initial pitch against the controller period
description: >
  The EV3 robot's controllers as the brick runs them (scenarios/robot/: gains from a
  41 x 53 table for freezing Model A, the fixed gain for LQR, EV3 sensor and duty
  quantisation, hard 8.3 V), at controller periods from 4 to 80 ms, with gains designed
  for the continuous plant (the thesis) or for its zero-order hold at the period (dlqr,
  the DARE of every table cell), on ideal timing, on the default brick timing profile
  (ev3dev stretch, CPython 3.5, from EV3 measurements: twrctl/data/timing/
  ev3dev-stretch-py35.json, its loop cost delaying every new duty, its jitter and spikes,
  seed 0) or on the C runtime's (deploy --runtime c: twrctl/data/timing/
  ev3dev-stretch-c.json, from the published figures for C on ev3dev, the same jitter
  and spikes), and with the wheel rate the robot reads (ev3dev's tacho `speed` as its
  driver computes it, twrctl/sim/tacho.py) or the true rate for reference
  (studies/wheel-rate.yaml compares the estimators). A profile cannot run a loop shorter
  than its cost, so its shortest periods are refused ("error"); `twrctl lut --set
  implementation.period=...` names the shortest period it holds with its margin (3 ms,
  the first column, is the C runtime's; 4 ms is the thesis's). 60 and 80 ms are past the
  requested range, to show where the two designs part.
base: ../scenarios/robot/twr-ev3-lqr.yaml
set:
  initial.pitch: 15
output: results/period/period
compute:
  kind: max_angle
  lo: 0
  hi: 30
  tol: 0.1
  coarse_step: 3
axes:
  - name: controller
    cases:
      - label: LQR
        set: {controller.kind: lqr}
      - label: freezing A table
        set: {controller.kind: freezing, model: A}
  - name: design
    path: implementation.design
    values: [continuous, discrete]
  - name: timing
    cases:
      - label: ideal
        set: {implementation.timing: none}
      - label: ev3dev-stretch-py35
        set: {implementation.timing: ev3dev-stretch-py35}
      # the C runtime (deploy --runtime c; issue 29)
      - label: ev3dev-stretch-c
        set: {implementation.timing: ev3dev-stretch-c}
  - name: wheel rate
    cases:
      - label: driver speed
        set: {implementation.wheel_rate: speed}
      - label: true rate
        set: {implementation.wheel_rate: exact}
  - name: period
    path: implementation.period
    values: [0.003, 0.004, 0.006, 0.008, 0.010, 0.014, 0.015, 0.020, 0.030, 0.040, 0.060,
             0.080]
    unit: s
table:
  columns: period
  digits: 1
