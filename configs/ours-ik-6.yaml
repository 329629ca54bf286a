# OURS (not a row of the paper): a generative DE model, every IK solution of a 6-DOF pose without a reference.
# The layer returns model.hypotheses configurations per pose (model.head, docs/models.md "Every solution of a
# pose"): the flow head, a conditional circular spline flow over the joint angles (zuko), trained by the likelihood
# of the sampled angles; its candidates are samples. Chosen over the winner-takes-all and von Mises heads by
# the coverage of the oracle's solutions (docs/models.md). `solve --solutions K` refines the K most spread of 4 K
# samples (--draws) and returns the distinct solutions; --model.flow_passes 2 samples faster (docs/models.md). --data.family takes any 6-joint family, a `family from-urdf` file
# included. Sized for a 2-core CPU (200,000 samples, 10 epochs: 6.4 minutes on one core of a 2-core AMD EPYC, docs/models.md).
test_after_fit: true
trainer:
  max_epochs: 10
data:
  family: dof6
  samples_per_config: 20000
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
  schedule_epochs: 10
  target: sincos
  head: flow
  hypotheses: 32
  angle_loss: 1.0
  pose_loss: 0.0
