# A region-of-attraction run as a file (twrctl reproduce runs it; the .h5 keeps the
# equivalent `twrctl roa` command in its `command` attribute).
name: EV3 regions of attraction, no input constraint
description: >
  Freezing control (Model A) against LQR on the EV3 robot without input saturation:
  the verdict of a 10 s run from each initial pitch and pitch rate.
scenario: ev3-freezing.yaml
compare: ev3-lqr.yaml
set: [saturation.kind=none]
pitch: "-90:90:5"
rate: "-600:600:50"
output: results/tables/roa-ev3-unconstrained.h5
