# 5-DOF manipulator family of GraphMatic (Pandey et al.), Table IV.
# Units as in the paper's table: lengths in cm, angles in degrees (converted to m / rad on load).
name: dof5
units: {length: cm, angle: deg}
# Collision capsule radius around every link (see docs/data.md for why 2 cm).
link_radius: 2.0
# The paper's link-length rule U_(i+1) = max(0.75 U_i +- 0.15 U_i, 5 cm), read as written: U_1 from the
# table, the later lengths from the rule only (the tables' ranges contradict it; docs/data.md compares
# the readings `rule`, `clipped` and `uniform`). A length with a single table value stays fixed.
length_rule: {sampling: rule, ratio: [0.6, 0.9], min: 5.0}
joints:
  - {theta: [0, 360], theta_off: 0,   a: 0,        d: [40, 60], alpha: 90,  length: d}
  - {theta: [0, 360], theta_off: 90,  a: [24, 36], d: 0,        alpha: 0,   length: a}
  - {theta: [0, 360], theta_off: 0,   a: [15, 20], d: 0,        alpha: 0,   length: a}
  - {theta: [0, 360], theta_off: -90, a: [9, 13],  d: 0,        alpha: -90, length: a}
  - {theta: [0, 360], theta_off: 0,   a: 0,        d: [5, 8],   alpha: 0,   length: d}
