# Tiny run on the double integrator (tests, quick checks).
run:
  run_dir: runs/double_integrator_gp
system:
  class_path: torchtraj.systems.DoubleIntegrator
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 20
model:
  class_path: approximators.ExactGP
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
  - class_path: torchtraj.strategies.SensitivityStrategy
  - class_path: torchtraj.strategies.SimulationStrategy
  - class_path: torchtraj.strategies.HaltonStrategy
budget: 4
