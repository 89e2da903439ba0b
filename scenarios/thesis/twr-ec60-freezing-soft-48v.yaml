name: TWR with Maxon EC60 flat 48 V, freezing, soft 48 V
description: Table 6.5, row 5.
plant:
  system: twr
  params: ev3
  motor: maxon-ec60-48v
model: A
controller:
  kind: freezing
  Q:
  - 20
  - 1
  - 1
  - 1
  - 5
  R:
  - 10
  - 10
saturation:
  kind: soft
  vmax: 48
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
reference:
  max_angle_deg: 88.0
  source: thesis Table 6.5
  twrctl_deg: 86.5
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|): cond(P) passes 1e11 at the EV3 boundary, so the P of any double-precision
    solver is dominated by rounding there and the maximum angle is the solver''s, not the dynamics''.
    With scipy''s Schur solver as the fallback every run above the value given here ends in
    ''controller failure'' (no finite solution) at x6 ~ 5e6 V within 0.07 s; the thesis''s MATLAB
    kept solving (x6 up to 2.3e18, Fig. 6.45). Near this numerical boundary the verdicts are
    not monotone (a run can fail at one angle and succeed 0.1 deg above), so the value depends
    on the angles the sweep tries and on rounding (a change of summation order in the gain moved
    it from 86.6 to 86.5); it is the first boundary found from the default sweep. The scipy-only
    reference path (solver: scipy) gives 86.3 deg: from 86.4 deg scipy''s balanced QZ reordering
    fails after 0.02 s (x6 ~ 1.2e4 V) at states where the fast path''s certified solution has
    cond(P) ~ 3e8 and scipy''s own unbalanced solve succeeds; the fast path goes on to 86.5.'
