# As manutec_r3_gp.yaml with an deep ensemble of MLPs as the approximator (no data filter).
seed_everything: 0
run:
  run_dir: runs/manutec_r3_ensemble
system:
  class_path: torchtraj.systems.ManutecR3
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 50
model:
  class_path: approximators.DeepEnsemble
  init_args:
    n_members: 5
    max_epochs: 500
    patience: 50
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3}
budget: 30
# the paper's hand-over weights and radii, recorded in run.json for evaluations with hand-over
handover: configs/handover/manutec_r3_paper.yaml
