# Tiny run on the pendulum swing-up (tests, quick checks).
run:
  run_dir: runs/pendulum_gp
system:
  class_path: torchtraj.systems.Pendulum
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
