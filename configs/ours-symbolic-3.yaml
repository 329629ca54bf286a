# OURS (not a row of the paper): the 3-DOF DE teacher that `distill --compose` turns into IK expressions
# (issue 23, docs/symbolic.md "Exact IK against ground truth"). DE-F-3 with the orientation given as the rotation
# matrix's entries (the dof3 closed form is rational in them: docs/symbolic.md), the angle-safe (sin theta, cos theta)
# target, its MSE plus the forward-kinematics loss, and a 3-component message (Cranmer et al.'s bottleneck: the
# dof3 IK needs the link lengths of the other joints, three numbers, docs/symbolic.md) that phi_e computes from the
# links alone (model.message_pose: false). Any 3-joint family: --data.family. Sized for a 2-core CPU: 10 minutes on
# one core, 3.98 cm on the extrapolation configuration; distilled, theta_1 composes into the exact atan2(r13, -r23),
# theta_2 and theta_3 into approximations.
test_after_fit: true
trainer:
  max_epochs: 60
data:
  family: dof3
  samples_per_config: 50000
  configs: 10
  validation_samples: 10000
  batch_size: 1000
  mode: de
  connectivity: full
  edge_features: pair
  orientation: matrix
  test_split: extrapolation
model:
  hidden_layers: 2
  hidden_units: 64
  message_size: 3
  message_pose: false   # phi_e sees the links (theta_off, alpha, U), not the pose: docs/symbolic.md compares both
  max_lr: 0.002
  schedule_epochs: 60
  target: sincos
  angle_loss: 1.0
  pose_loss: 1.0
