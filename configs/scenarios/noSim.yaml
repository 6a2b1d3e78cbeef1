# Scenario noSim (paper Sec. III-A): overlay on a manutec_r3_*.yaml config,
#   torchtraj fit --config configs/manutec_r3_gp.yaml --config configs/scenarios/noSim.yaml
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3}
