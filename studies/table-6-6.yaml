name: Thesis Table 6.6 - maximum initial pitch, simulation columns
description: >
  The EV3 robot with its own motor: no input constraint, hard and soft constraints at
  8.3 V; Models A, B and AB; and the model-uncertainty test of section 6.5.3 (the plant
  has M = 0.70 kg and H = 0.23 m, 10 % more than the nominal 0.64 kg and 0.21 m the
  controllers are designed on; the text of 6.5.3 gives 12.5 deg for Models A and B with the
  EKF, and 12.6 deg a paragraph later). The LEGO EV3 column of the thesis is hardware and is not
  simulated here. Rows marked "not in the thesis" are twrctl's additions.
base: bases/twr-ev3.yaml
set:
  controller.on_solver_failure: stop  # compared with the thesis's MATLAB
output: results/tables/table-6-6
compute:
  kind: max_angle
axes:
  - name: controller
    cases:
      - label: LQR
        set: {controller.kind: lqr, model: A}
      - label: LQG
        set: {controller.kind: lqg, model: A}
      - label: Freezing (Model A)
        set: {controller.kind: freezing, model: A}
      - label: Freezing with EKF (Model A)
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: A}
      - label: Freezing (Model B)
        set: {controller.kind: freezing, model: B}
      - label: Freezing with EKF (Model B)
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: B}
      - label: Freezing (Model AB)
        set: {controller.kind: freezing, model: AB}
      - label: Freezing with EKF (Model AB)
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: AB}
      - label: "+10% M, H: LQG"
        set: {controller.kind: lqg, model: A, plant.params: {preset: ev3, M: 0.70, H: 0.23},
              design.params: ev3}
      - label: "+10% M, H: Freezing with EKF (Model A)"
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: A,
              plant.params: {preset: ev3, M: 0.70, H: 0.23}, design.params: ev3}
      - label: "+10% M, H: Freezing with EKF (Model B)"
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: B,
              plant.params: {preset: ev3, M: 0.70, H: 0.23}, design.params: ev3}
      - label: "+10% M, H: Freezing with EKF (Model AB)"
        set: {controller.kind: freezing-ekf, estimator.form: thesis, model: AB,
              plant.params: {preset: ev3, M: 0.70, H: 0.23}, design.params: ev3}
      - label: "+10% M, H: LQR (not in the thesis)"
        set: {controller.kind: lqr, model: A, plant.params: {preset: ev3, M: 0.70, H: 0.23},
              design.params: ev3}
      - label: "+10% M, H: Freezing (Model A) (not in the thesis)"
        set: {controller.kind: freezing, model: A,
              plant.params: {preset: ev3, M: 0.70, H: 0.23}, design.params: ev3}
      - label: "+10% M, H: Freezing (Model AB) (not in the thesis)"
        set: {controller.kind: freezing, model: AB,
              plant.params: {preset: ev3, M: 0.70, H: 0.23}, design.params: ev3}
  - name: constraint
    cases:
      - label: unconstrained
        set: {saturation.kind: none}
      - label: hard 8.3 V
        set: {saturation.kind: hard, saturation.vmax: 8.3}
      - label: soft 8.3 V
        set: {saturation.kind: soft, saturation.vmax: 8.3}
table:
  columns: constraint
reference:
  source: thesis Table 6.6 (section 6.6; values from sections 6.5.1-6.5.3)
  unit: deg
  tolerance: 0.1
  cells:
    - {at: {controller: LQR, constraint: unconstrained}, value: 65.7}
    - {at: {controller: LQR, constraint: hard 8.3 V}, value: 20.9}
    - {at: {controller: LQR, constraint: soft 8.3 V}, text: Incapable, skip: true,
       note: &incapable "the soft constraint (eq. 6.7-6.18) augments the freezing
              design with a sixth state; the thesis (and twrctl) apply it to the freezing
              controllers only"}
    - {at: {controller: LQG, constraint: unconstrained}, value: 65.7}
    - {at: {controller: LQG, constraint: hard 8.3 V}, value: 20.9}
    - {at: {controller: LQG, constraint: soft 8.3 V}, text: Incapable, skip: true,
       note: *incapable}
    - {at: {controller: Freezing (Model A), constraint: unconstrained}, value: 87.2}
    - {at: {controller: Freezing (Model A), constraint: hard 8.3 V}, value: 20.9}
    - {at: {controller: Freezing (Model A), constraint: soft 8.3 V}, value: 16.8,
       note: &soft "soft constraint, on_solver_failure: stop, double precision (the thesis's
         MATLAB's): the limit is where a step of the 6-state augmented CARE (cond(P) grows
         about as x6^2, past 1e20) has no solution the acceptance rule accepts
         (control/acceptance.py accepts); results/soft-limits/soft-limits.md gives, per cell, this
         limit measured from perturbed starts and with 1 and 2 BLAS threads (a range where
         they differ), the limit with on_solver_failure: hold (the robot's: it falls) and
         what ends its first failing run. The thesis's MATLAB accepted steps past ours, so
         its soft-constraint numbers are not reproduced to 0.1 deg"}
    - {at: {controller: Freezing with EKF (Model A), constraint: unconstrained}, value: 87.2}
    - {at: {controller: Freezing with EKF (Model A), constraint: hard 8.3 V}, value: 20.9}
    - {at: {controller: Freezing with EKF (Model A), constraint: soft 8.3 V}, value: 14.1,
       note: &ekfsoft "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis): the filter on x1..x4 and x6, driven by w and stepped as
         the listing steps it, lags the state while x6 grows by orders of magnitude, and
         its estimated pitch in the feedback drives x6 away (what ends the first failing run
         is in the next note). Stepped as
         the plant (estimator.step: plant) the same filter changes nothing against the run
         without it (docs/guide/thesis-numbers.md)"}
    - {at: {controller: Freezing (Model B), constraint: unconstrained}, value: 90}
    - {at: {controller: Freezing (Model B), constraint: hard 8.3 V}, value: 20.8}
    - {at: {controller: Freezing with EKF (Model B), constraint: unconstrained}, value: 90}
    - {at: {controller: Freezing with EKF (Model B), constraint: hard 8.3 V}, value: 20.8}
    - {at: {controller: Freezing with EKF (Model B), constraint: soft 8.3 V}, value: 14.1,
       note: *ekfsoft}
    - {at: {controller: Freezing (Model AB), constraint: unconstrained}, value: 90}
    - {at: {controller: Freezing (Model AB), constraint: hard 8.3 V}, value: 20.8}
    - {at: {controller: Freezing with EKF (Model AB), constraint: unconstrained}, value: 90}
    - {at: {controller: Freezing with EKF (Model AB), constraint: hard 8.3 V}, value: 20.8}
    - {at: {controller: Freezing with EKF (Model AB), constraint: soft 8.3 V}, value: 14.3,
       note: &ekfsoftab "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis), Model AB switched as the printed Gyroboy_Nonlinear_Model_5s
         does (Model A for |x3| <= 10 deg, else B): 14.6 deg, 0.3 above the thesis's 14.3
         (also in its text, 6.5.2); 14.7 deg ends as the other EKF-soft cells do (x6 runs
         away, controller failure at 0.33 s), and in double precision the limit is 14.6 too.
         The same switch gives the thesis's 19.7 deg at 12 V and 13.0 deg with the +10 % mass
         and height (Table 6.6); a 7 deg switch (model.switch_angle: 7, the 'Model AB7' named
         in the model function of A.6.3) gives 14.3 here but 19.5 and 12.9 there, 5 deg gives
         14.2 here. The cause is not found"}
    - {at: {controller: "+10% M, H: LQG", constraint: hard 8.3 V}, value: 19.7}
    - {at: {controller: "+10% M, H: LQG", constraint: soft 8.3 V}, text: Incapable,
       skip: true, note: *incapable}
    - {at: {controller: "+10% M, H: Freezing with EKF (Model A)", constraint: soft 8.3 V},
       value: 12.5, note: *ekfsoft}
    - {at: {controller: "+10% M, H: Freezing with EKF (Model B)", constraint: soft 8.3 V},
       value: 12.5, note: *ekfsoft}
    - {at: {controller: "+10% M, H: Freezing with EKF (Model AB)", constraint: soft 8.3 V},
       value: 13.0, note: *ekfsoft}
    - {at: {controller: "+10% M, H: LQR (not in the thesis)", constraint: soft 8.3 V},
       text: "—", skip: true, note: *incapable}
