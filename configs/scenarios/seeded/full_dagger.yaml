# Lever: scenario full (seeded Halton) plus a fifth strategy that solves from states where the
# current policy's rollouts from fresh probe starts leave the box (DAgger-like, see
# torchtraj/strategies/dagger.py).  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
  - class_path: torchtraj.strategies.DAggerStrategy
    init_args: {probes: 16, radius: 0.3, horizon: 1.5, lead: 0.1}
