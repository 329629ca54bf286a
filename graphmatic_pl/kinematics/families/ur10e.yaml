# Universal Robots UR10e (e-Series), standard D-H as UR publishes them: "DH parameters for calculations of
# kinematics and dynamics", Universal Robots support article, UR10e row (a_2 = -0.6127 m, a_3 = -0.57155 m,
# d_1 = 0.1807 m, d_4 = 0.17415 m, d_5 = 0.11985 m, d_6 = 0.11655 m): not the CB3 UR10's (ur10.yaml).
# Joint limits: +-360 deg on every joint (UR user manual), kept as they are (multi-turn, not wrapped). No
# meshes: each link is a capsule of link_radius.
# The family: every row scaled by a factor in [0.8, 1.2] (docs/robots.md).
name: ur10e
units: {length: m, angle: deg}
link_radius: 0.05
length_rule: {sampling: scale, scale: [0.8, 1.2]}
joints:
  - {theta: [-360, 360], theta_off: 0, a: 0,        d: 0.1807,  alpha: 90}
  - {theta: [-360, 360], theta_off: 0, a: -0.6127,  d: 0,       alpha: 0}
  - {theta: [-360, 360], theta_off: 0, a: -0.57155, d: 0,       alpha: 0}
  - {theta: [-360, 360], theta_off: 0, a: 0,        d: 0.17415, alpha: 90}
  - {theta: [-360, 360], theta_off: 0, a: 0,        d: 0.11985, alpha: -90}
  - {theta: [-360, 360], theta_off: 0, a: 0,        d: 0.11655, alpha: 0}
