# OURS (not a row of the paper): RG-N-6-4-35 with forward-kinematics feedback, the pose error of theta_ref on every
# node (data.feedback: true), and the wrapped residual as its target (model.target: residual). See docs/models.md.
# Paper's settings otherwise: 2,000,000 samples per configuration, batch 5000, up to 1000 epochs (defaults.yaml).
data:
  family: dof6
  samples_per_config: 2000000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: rg
  connectivity: neighbour
  feedback: true
model:
  hidden_layers: 4
  hidden_units: 35
  message_size: 6
  max_lr: 0.002
  target: residual
