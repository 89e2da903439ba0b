name: Thesis Table 6.3 - maximum initial pitch with the Maxon EC 32 flat 15 W motors
description: >
  Model A with the EV3 body and the Maxon EC 32 flat 15 W motors of Table 6.2 (12, 24
  and 48 V; Kb = Kt = the torque constant in SI, rotor inertia 35 g cm^2), each supplied
  at its nominal voltage. Body mass: the text says the robot's mass is kept, but the
  thesis's numbers are reproduced (every LQR and freezing cell, to 0.1 deg) only with
  the mass bookkeeping of its EC 60 script (appendix A.5.4) applied to these motors:
  M = 0.64 + 2 x 0.057 (two EC 32) - 0.160 (two LEGO motors) = 0.594 kg. With M = 0.64
  kg every cell comes out 0.7 deg lower (LQR hard: 27.7, 29.1, 28.9 deg); run
  `twrctl study studies/table-6-3.yaml --set plant.params.M=0.64 -o
  results/studies/table-6-3-mass-0.64` to see that table.
base: bases/twr-ev3.yaml
set:
  controller.on_solver_failure: stop  # compared with the thesis's MATLAB
  saturation.vmax: null          # each motor's own nominal voltage
  plant.params.M: 0.594          # kg: 0.64 + 2 x 0.057 - 0.160, as the EC 60 script does
output: results/tables/table-6-3
compute:
  kind: max_angle
axes:
  - name: controller
    cases:
      - label: LQR, hard
        set: {controller.kind: lqr, saturation.kind: hard}
      - label: LQG, hard
        set: {controller.kind: lqg, saturation.kind: hard}
      - label: Freezing, hard
        set: {controller.kind: freezing, saturation.kind: hard}
      - label: Freezing with EKF, hard
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: hard}
      - label: Freezing, soft
        set: {controller.kind: freezing, saturation.kind: soft}
      - label: Freezing with EKF, soft
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: soft}
  - name: motor
    path: plant.motor
    values: [maxon-ec32-12v, maxon-ec32-24v, maxon-ec32-48v]
    labels: [EC32 12V, EC32 24V, EC32 48V]
table:
  columns: motor
reference:
  source: thesis Table 6.3 (section 6.5.2)
  unit: deg
  tolerance: 0.1
  cells:
    - {at: {controller: "LQR, hard", motor: EC32 12V}, value: 28.4}
    - {at: {controller: "LQR, hard", motor: EC32 24V}, value: 29.8}
    - {at: {controller: "LQR, hard", motor: EC32 48V}, value: 29.6}
    - {at: {controller: "LQG, hard", motor: EC32 12V}, value: 28.4}
    - {at: {controller: "LQG, hard", motor: EC32 24V}, value: 29.8}
    - {at: {controller: "LQG, hard", motor: EC32 48V}, value: 29.6}
    - {at: {controller: "Freezing, hard", motor: EC32 12V}, value: 28.7}
    - {at: {controller: "Freezing, hard", motor: EC32 24V}, value: 29.9}
    - {at: {controller: "Freezing, hard", motor: EC32 48V}, value: 29.6}
    - {at: {controller: "Freezing with EKF, hard", motor: EC32 12V}, value: 28.7}
    - {at: {controller: "Freezing with EKF, hard", motor: EC32 24V}, value: 29.9}
    - {at: {controller: "Freezing with EKF, hard", motor: EC32 48V}, value: 29.6}
    - {at: {controller: "Freezing, soft", motor: EC32 12V}, value: 22.9,
       note: &soft "soft constraint, on_solver_failure: stop, double precision (the thesis's
         MATLAB's): the limit is where a step of the 6-state augmented CARE (cond(P) grows
         about as x6^2, past 1e20) has no solution the acceptance rule accepts
         (control/acceptance.py accepts); results/soft-limits/soft-limits.md gives, per cell, this
         limit measured from perturbed starts and with 1 and 2 BLAS threads (a range where
         they differ), the limit with on_solver_failure: hold (the robot's: it falls) and
         what ends its first failing run. The thesis's MATLAB accepted steps past ours, so
         its soft-constraint numbers are not reproduced to 0.1 deg"}
    - {at: {controller: "Freezing, soft", motor: EC32 24V}, value: 22.1,
       note: *soft}
    - {at: {controller: "Freezing, soft", motor: EC32 48V}, value: 20.7,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft", motor: EC32 12V}, value: 20.0,
       note: &ekfsoft "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis): the filter on x1..x4 and x6, driven by w and stepped as
         the listing steps it, lags the state while x6 grows by orders of magnitude, and
         its estimated pitch in the feedback drives x6 away (what ends the first failing run
         is in the next note). Stepped as
         the plant (estimator.step: plant) the same filter changes nothing against the run
         without it (docs/guide/thesis-numbers.md)"}
    - {at: {controller: "Freezing with EKF, soft", motor: EC32 24V}, value: 19.6,
       note: *ekfsoft}
    - {at: {controller: "Freezing with EKF, soft", motor: EC32 48V}, value: 18.9,
       note: "soft constraint with the thesis's EKF for it (A.6.12, estimator.form:
         thesis): 18.7 deg, 0.2 below the thesis's 18.9. Unlike the EV3's cells, the first
         failing angle, 18.8 deg, does not end in the first 0.4 s: the robot is at -8 deg
         when x6 passes 1e19 V at 1.14 s and no precision the engine offers solves the
         6-state CARE (controller failure; in double precision at 1.08 s, the same limit).
         The thesis's MATLAB solved that CARE with x6 up to 2.3e18 V (Fig. 6.45), so this
         limit is the solver's, not the robot's (docs/guide/thesis-numbers.md)"}
