# OURS (not a row of the paper): a generative DE model, every IK solution of a 3-DOF pose without a reference.
# The layer returns model.hypotheses configurations per pose (model.head, docs/models.md "Every solution of a
# pose"); each is (sin theta, cos theta) per joint, trained by the head's angle loss against the sampled angles
# (the relaxed winner-takes-all MSE, or a von Mises mixture's likelihood) plus every candidate's forward-kinematics
# loss on its graph's own chain. `solve --solutions K` refines the K candidates and returns the distinct
# solutions. Sized for a 2-core CPU (11 minutes on one core of a 2-core AMD EPYC, docs/models.md).
test_after_fit: true
trainer:
  max_epochs: 30
data:
  family: dof3
  samples_per_config: 50000
  configs: 10
  validation_samples: 10000
  batch_size: 1000
  mode: de
  connectivity: full
  test_split: extrapolation
model:
  hidden_layers: 3
  hidden_units: 64
  message_size: 16
  max_lr: 0.002
  schedule_epochs: 30
  target: sincos
  head: wta
  hypotheses: 8
  angle_loss: 1.0
  pose_loss: 1.0
