# Scenario noHalt with the adjoint strategy on co-state components (peaks of each |lambda_j|): overlay on a manutec_r3_*.yaml config,
#   torchtraj fit --config configs/manutec_r3_gp.yaml --config configs/scenarios/adjoint_components/noHalt.yaml
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1, signal: components}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
