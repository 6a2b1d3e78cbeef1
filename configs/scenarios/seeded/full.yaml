# Scenario full with the Halton sequence scrambled by the run's seed (seed_everything), so that
# seeds differ and a seed-to-seed spread can be measured (the unscrambled paper sequence gives the
# GP pipeline the identical run for every seed).  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
