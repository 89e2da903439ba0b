name: TWR EV3 with +10% mass and height, freezing-ekf Model B, soft 8.3 V
description: 'Model uncertainty (thesis 6.5.3): the plant has M = 0.70 kg, H = 0.23 m; the controller
  is designed on the nominal EV3 parameters.'
plant:
  system: twr
  params:
    preset: ev3
    M: 0.7
    H: 0.23
  motor: ev3-large
model: B
controller:
  kind: freezing-ekf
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
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
design:
  params: ev3
reference:
  max_angle_deg: 12.5
  source: thesis Table 6.6 (model uncertainty)
  twrctl_deg: 12.2
  note: 'The soft-constrained CARE loses stabilisability as |x6| grows past Vmax (the coupling
    phi(x6)/x6 ~ Vmax/|x6|): cond(P) passes 1e11 at 14.1 deg and 5e15 at 14.6 deg, so the P
    of any double-precision solver is dominated by rounding there and the maximum angle is the
    solver''s, not the dynamics''. With scipy''s Schur solver as the fallback every run above
    the value given here ends in ''controller failure'' (no finite solution) at x6 ~ 5e6 V within
    0.07 s; the thesis''s MATLAB kept solving (x6 up to 2.3e18, Fig. 6.45). Near this numerical
    boundary the verdicts are not monotone (a run can fail at one angle and succeed 0.1 deg
    above), so the value depends on the angles the sweep tries; it is the first boundary found
    from the default sweep.'
