# 3-DOF manipulator family of GraphMatic (Pandey et al.), Table III.
# Units as in the paper's table: lengths in cm, angles in degrees (converted to m / rad on load).
name: dof3
units: {length: cm, angle: deg}
# Collision capsule radius around every link (see docs/data.md for why 2 cm).
link_radius: 2.0
joints:
  - {theta: [0, 360], theta_off: 0,  a: 0,        d: [40, 60], alpha: 90, length: d}
  - {theta: [0, 360], theta_off: 90, a: [24, 36], d: 0,        alpha: 0,  length: a}
  - {theta: [0, 360], theta_off: 0,  a: [15, 20], d: 0,        alpha: 0,  length: a}
