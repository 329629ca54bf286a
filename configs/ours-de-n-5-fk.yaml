# OURS (not a row of the paper): DE-N-5-4-35 with an angle-safe target, (sin theta, cos theta) per joint
# (model.target: sincos), trained on the forward-kinematics loss of its angles alone (model.angle_loss: 0,
# model.pose_loss: 1): the position and orientation error of FK(theta_pred) on each graph's own chain, so that the
# model can settle on one of the several IK solutions of a pose instead of their mean. The paper's graph, layer
# sizes and training settings otherwise: 1,000,000 samples per configuration, batch 5000. See docs/models.md.
data:
  family: dof5
  samples_per_config: 1000000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: de
  connectivity: neighbour
model:
  hidden_layers: 4
  hidden_units: 35
  message_size: 6
  max_lr: 0.002
  target: sincos
  angle_loss: 0.0
  pose_loss: 1.0
