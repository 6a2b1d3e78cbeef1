# Lever: scenario full (seeded Halton) with 80 instead of 40 data points per trajectory.
# Overlay on a manutec_r3_*.yaml config.
points_per_trajectory: 80
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
