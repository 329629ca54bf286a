# OURS (not a row of the paper): ours-symbolic-3 with every message linear in its edge's link lengths
# (model.message_lengths: linear; issue 23, docs/symbolic.md "Messages linear in the lengths"): phi_e, blind to the
# lengths, gives the matrix that multiplies them, so a message has the units of a length and the node model's law,
# which divides by a length, stays a short formula of the messages. Any 3-joint family: --data.family. Sized for a
# 2-core CPU: about 4 minutes on one core (the data generated first on first use).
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
  message_lengths: linear   # each message a linear map of the edge's lengths U_s, U_r
  max_lr: 0.002
  schedule_epochs: 60
  target: sincos
  angle_loss: 1.0
  pose_loss: 1.0
