# Tiny run on the double integrator with a small MC-dropout MLP (tests, quick checks).
run:
  run_dir: runs/double_integrator_mc_dropout
system:
  class_path: torchtraj.systems.DoubleIntegrator
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 20
model:
  class_path: approximators.MCDropoutMLP
  init_args:
    width: 32
    depth: 2
    max_epochs: 30
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
  - class_path: torchtraj.strategies.SensitivityStrategy
  - class_path: torchtraj.strategies.SimulationStrategy
  - class_path: torchtraj.strategies.HaltonStrategy
budget: 4
