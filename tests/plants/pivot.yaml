# The pendulum on a fixed pivot of tests/plants/pivot_pendulum.py (README, "Adding a plant"):
#   TWRCTL_PLANTS=tests/plants/pivot_pendulum.py twrctl sweep-angle tests/plants/pivot.yaml
name: pivot pendulum, freezing, 0.5 N m
plant: {system: pivot}
controller: {kind: freezing, Q: [10, 1], R: [1]}
saturation: {kind: hard, vmax: 0.5}   # N m
initial: {pitch: 5}
simulation: {dt: 0.001, duration: 5}
