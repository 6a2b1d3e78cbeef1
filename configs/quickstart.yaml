# The README's quick start: the Manutec r3 with the exact GP and all four strategies,
# 8 trajectories (the paper uses 30: configs/manutec_r3_gp.yaml).
seed_everything: 0
trainer:
  run_dir: runs/quickstart
system:
  class_path: torchtraj.systems.ManutecR3
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 50
model:
  class_path: approximators.ExactGP
  init_args:
    lengthscale_lower: 0.5   # standardised inputs; see RESULTS.md
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
  - class_path: torchtraj.strategies.SensitivityStrategy
  - class_path: torchtraj.strategies.SimulationStrategy
  - class_path: torchtraj.strategies.HaltonStrategy
budget: 8
# the paper's hand-over weights and radii, recorded in run.json for evaluations with hand-over
handover: configs/handover/manutec_r3_paper.yaml
