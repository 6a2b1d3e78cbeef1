# Lever: scenario full (seeded Halton) with the 40 data points of a trajectory spaced half uniformly,
# half where the control changes fast (bang-bang switches, ends of constrained arcs).
# Overlay on a manutec_r3_*.yaml config.
point_spacing: control
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
