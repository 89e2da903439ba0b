name: What the robot will do at the period it really holds - maximum initial pitch against the controller period
description: >
  The EV3 robot's controllers as the brick runs them (scenarios/robot/: gains from a
  41 x 53 table for freezing Model A, the fixed gain for LQR, EV3 sensor and duty
  quantisation, hard 8.3 V), at controller periods from 4 to 80 ms, with gains designed
  for the continuous plant (the thesis) or for its zero-order hold at the period (dlqr,
  the DARE of every table cell), on ideal timing, on the default brick timing profile
  (ev3dev stretch, CPython 3.5: the 5.8 ms loop cost delays every new duty by 4.9 ms,
  0.5 ms normal jitter, a 42 ms spike every 10 s on average, seed 0) or on the C
  runtime's (deploy --runtime c: a 1.55 ms loop, the same jitter and spikes). The Python
  profile cannot run a loop shorter than its 5.8 ms cost, so its 3 and 4 ms cells are
  refused ("error"); 6 and 8 ms run without its 1.5x margin (9 ms). The C profile holds
  the thesis's 4 ms and 3 ms (its shortest with margin). 60 and 80 ms are past the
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
      # the C runtime (deploy --runtime c; issue 29): 1.55 ms a loop, holds 3 ms with margin
      - label: ev3dev-stretch-c
        set: {implementation.timing: ev3dev-stretch-c}
  - name: period
    path: implementation.period
    values: [0.003, 0.004, 0.006, 0.008, 0.010, 0.015, 0.020, 0.030, 0.040, 0.060, 0.080]
    unit: s
table:
  columns: period
  digits: 1
