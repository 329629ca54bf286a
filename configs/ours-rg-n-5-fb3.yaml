# OURS (not a row of the paper): the recommended 5-DOF reference-guided model, RG-N-5-4-35 with forward-kinematics
# feedback (data.feedback: the pose error of theta_ref on every node), the wrapped residual as its target and three
# feedback rounds with shared weights (a learned iterative solver). The paper's graph, layer sizes and training
# settings otherwise: 1,000,000 samples per configuration, batch 5000 (defaults.yaml). See docs/models.md.
data:
  family: dof5
  samples_per_config: 1000000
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
  rounds: 3
