# Universal Robots UR5e (e-Series), standard D-H as UR publishes them: "DH parameters for calculations of
# kinematics and dynamics", Universal Robots support article, UR5e row (a_2 = -0.425 m, a_3 = -0.3922 m,
# d_1 = 0.1625 m, d_4 = 0.1333 m, d_5 = 0.0997 m, d_6 = 0.0996 m): not the CB3 UR5's (ur5.yaml).
# Joint limits: +-360 deg on every joint (UR user manual), kept as they are (multi-turn, not wrapped). No
# meshes: each link is a capsule of link_radius (an approximation of the tubes).
# The family: every row scaled by a factor in [0.8, 1.2] (docs/robots.md).
name: ur5e
units: {length: m, angle: deg}
link_radius: 0.04
length_rule: {sampling: scale, scale: [0.8, 1.2]}
joints:
  - {theta: [-360, 360], theta_off: 0, a: 0,       d: 0.1625, alpha: 90}
  - {theta: [-360, 360], theta_off: 0, a: -0.425,  d: 0,      alpha: 0}
  - {theta: [-360, 360], theta_off: 0, a: -0.3922, d: 0,      alpha: 0}
  - {theta: [-360, 360], theta_off: 0, a: 0,       d: 0.1333, alpha: 90}
  - {theta: [-360, 360], theta_off: 0, a: 0,       d: 0.0997, alpha: -90}
  - {theta: [-360, 360], theta_off: 0, a: 0,       d: 0.0996, alpha: 0}
