# A region-of-attraction run as a file (twrctl reproduce runs it; the .h5 keeps the
# equivalent `twrctl roa` command in its `command` attribute).
name: EV3 regions of attraction, hard constraint at 8.3 V
description: >
  Freezing control (Model A) against LQR on the EV3 robot, hard saturation at 8.3 V:
  the verdict of a 10 s run from each initial pitch and pitch rate.
scenario: ev3-freezing.yaml
compare: ev3-lqr.yaml
pitch: "-30:30:2"
rate: "-200:200:20"
output: results/tables/roa-ev3-hard-8.3V.h5
