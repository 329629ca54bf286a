# The bundled ABB IRB 120 family (graphmatic_pl/kinematics/families/irb120.yaml: ABB's dimensions, every row
# scaled by a factor in [0.8, 1.2]) with its joint ranges narrowed to one IK branch (issue 23: a spherical wrist's
# IK as a function of the pose): the shoulder in front (axis 1 within +-90 deg, the wrist centre ahead of axis 1:
# axis 2 0..90 deg), one elbow (axis 3 -70..60 deg) and the wrist not flipped (axis 5 5..120 deg). Within these
# ranges every reachable pose has exactly one solution: 100 % of 3,000 poses of nominal and scaled arms by EAIK's
# full solution set (benchmarks/symbolic_ik.py branches; docs/symbolic.md).
name: irb120-one-branch
units: {length: m, angle: deg}
link_radius: 0.04
length_rule: {sampling: scale, scale: [0.8, 1.2]}
joints:
  - {theta: [-90, 90],   theta_off: 0,   a: 0,    d: 0.29,  alpha: -90}
  - {theta: [0, 90],     theta_off: -90, a: 0.27, d: 0,     alpha: 0}
  - {theta: [-70, 60],   theta_off: 0,   a: 0.07, d: 0,     alpha: -90}
  - {theta: [-160, 160], theta_off: 0,   a: 0,    d: 0.302, alpha: 90}
  - {theta: [5, 120],    theta_off: 0,   a: 0,    d: 0,     alpha: -90}
  - {theta: [-180, 180], theta_off: 180, a: 0,    d: 0.072, alpha: 0}
