# A 3-DOF family that is not one of the paper's (issue 23: the symbolic pipeline, unchanged, on another family):
# the paper's dof3 with the shoulder axis tilted the other way (alpha_1 = -90 deg), a 30 deg offset on the base
# joint, no offset on the shoulder and -45 deg on the elbow. Its closed form differs from dof3's in signs and in
# the offsets' constants (docs/symbolic.md). Lengths, ranges and the rule as dof3's.
name: dof3-tilted
units: {length: cm, angle: deg}
link_radius: 2.0
length_rule: {sampling: rule, ratio: [0.6, 0.9], min: 5.0}
joints:
  - {theta: [0, 360], theta_off: 30,  a: 0,        d: [40, 60], alpha: -90, length: d}
  - {theta: [0, 360], theta_off: 0,   a: [24, 36], d: 0,        alpha: 0,   length: a}
  - {theta: [0, 360], theta_off: -45, a: [15, 20], d: 0,        alpha: 0,   length: a}
