# OURS (not a row of the paper): the 3-DOF DE teacher under 1 cm (issue 23, docs/symbolic.md "Exact IK against
# ground truth", row m3-pose-500k-e60). ours-symbolic-3's design (DE-F-3, the rotation matrix's entries, the
# (sin theta, cos theta) target with the forward-kinematics loss, a 3-component message) with phi_e seeing the pose
# (model.message_pose: true), ten times the data and 60 epochs: 0.97 cm and 1.0 deg (geodesic) on the extrapolation
# configuration, in 52 minutes on one core of a 2-core AMD EPYC (the 5,000,000 samples generated once, on first
# use). Distilled, theta_1 composes into the exact atan2(r13, -r23) as ours-symbolic-3's does; theta_2 and theta_3
# into approximations. ours-symbolic-3 stays the 10-minute teacher of the README's end-to-end road.
test_after_fit: true
trainer:
  max_epochs: 60
data:
  family: dof3
  samples_per_config: 500000
  configs: 10
  validation_samples: 10000
  batch_size: 2000
  mode: de
  connectivity: full
  edge_features: pair
  orientation: matrix
  test_split: extrapolation
model:
  hidden_layers: 2
  hidden_units: 64
  message_size: 3
  message_pose: true    # phi_e sees the pose too: the more accurate teacher (docs/symbolic.md compares both)
  max_lr: 0.002
  schedule_epochs: 60
  target: sincos
  angle_loss: 1.0
  pose_loss: 1.0
