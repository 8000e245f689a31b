"""The names of the S3 chain's links, joints and vehicles (docs/physics.md), in a module that imports nothing.

`hopplan.model` builds the chain on them and re-exports them; the figures take them from here,
so the figure worker (figures.worker) draws without importing Pinocchio.
"""

LINKS = ("L1", "L2", "L3", "L4")
JOINTS = ("q4", "q5", "q6")  # JOINTS[i] joins LINKS[i] and LINKS[i + 1]
VEHICLES = {"AB1": ("L1", "L2"), "AB2": ("L3", "L4")}
BODY_LINK = {"AB1": "L1", "AB2": "L4"}  # the body link of each vehicle (its pose is the vehicle's)
