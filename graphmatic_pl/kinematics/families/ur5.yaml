# Universal Robots UR5 (CB3; the e-Series UR5e has other rows: ur5e.yaml), standard D-H as UR publishes them:
# "DH parameters for calculations of kinematics and dynamics", Universal Robots support article
# (a_2 = -0.425 m, a_3 = -0.39225 m, d_1 = 0.089159 m, d_4 = 0.10915 m, d_5 = 0.09465 m, d_6 = 0.0823 m).
# Joint limits: +-360 deg on every joint (UR user manual), sampled over one turn. No meshes: each link is a
# capsule of link_radius (an approximation of the 75-90 mm diameter tubes).
# The family: every row scaled by a factor in [0.8, 1.2] (docs/robots.md).
name: ur5
units: {length: m, angle: deg}
link_radius: 0.04
length_rule: {sampling: scale, scale: [0.8, 1.2]}
joints:
  - {theta: [-180, 180], theta_off: 0, a: 0,        d: 0.089159, alpha: 90}
  - {theta: [-180, 180], theta_off: 0, a: -0.425,   d: 0,        alpha: 0}
  - {theta: [-180, 180], theta_off: 0, a: -0.39225, d: 0,        alpha: 0}
  - {theta: [-180, 180], theta_off: 0, a: 0,        d: 0.10915,  alpha: 90}
  - {theta: [-180, 180], theta_off: 0, a: 0,        d: 0.09465,  alpha: -90}
  - {theta: [-180, 180], theta_off: 0, a: 0,        d: 0.0823,   alpha: 0}
