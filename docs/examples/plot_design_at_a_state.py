"""
The freezing design along the pitch
===================================

``twrctl.design(scenario, state=...)`` is a scenario's controller at a state: for
freezing control, the state-dependent coefficients A(x), B(x) of Model A at that pitch
and the CARE's gain K(x), Riccati solution S(x) and closed-loop poles E(x) there, as
``control.lqr`` would return them for that frozen model. Here the pitch gain K3 and the
slowest pole, from the upright to 85 deg.
"""
import matplotlib.pyplot as plt
import numpy as np

import twrctl

pitches = np.arange(0, 86, 5)
designs = [twrctl.design("example:thesis/twr-ev3-freezing-A", state={"pitch": p})
           for p in pitches]
k3 = [d.K[0, d.states.index("pitch")] for d in designs]
slowest = [d.E.real.max() for d in designs]

up = designs[0]
K, S, E = twrctl.lqr(up.A, up.B, up.Q, up.R)  # the same triple, from the matrices
print("K at the upright:", np.round(K[0], 4))
print("largest |K - design.K|:", float(np.abs(K - up.K).max()))

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(8, 3.5))
ax1.plot(pitches, k3, "o-")
ax1.set_xlabel("pitch [deg]")
ax1.set_ylabel(f"K3 [{up.input_units}/rad]")
ax2.plot(pitches, slowest, "o-")
ax2.set_xlabel("pitch [deg]")
ax2.set_ylabel("slowest closed-loop pole [1/s]")
fig.tight_layout()
