# OURS (not a row of the paper): the recommended 3-DOF reference-guided model, RG-N-3-2-32 with forward-kinematics
# feedback (data.feedback: the pose error of theta_ref on every node), the wrapped residual as its target and three
# feedback rounds with shared weights (a learned iterative solver). The paper's graph, layer sizes and training
# settings otherwise: 500,000 samples per configuration, batch 5000 (defaults.yaml). See docs/models.md.
data:
  family: dof3
  samples_per_config: 500000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: rg
  connectivity: neighbour
  feedback: true
model:
  hidden_layers: 2
  hidden_units: 32
  message_size: 6
  max_lr: 0.002
  target: residual
  rounds: 3
