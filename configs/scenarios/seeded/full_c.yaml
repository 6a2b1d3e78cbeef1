# Scenario full with the adjoint strategy on co-state components and a seeded, scrambled Halton
# sequence (see seeded/full.yaml).  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1, signal: components}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
