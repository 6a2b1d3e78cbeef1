# Lever: seeded Halton starts and the DAgger-like strategy taking turns.  Overlay on a
# manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
  - class_path: torchtraj.strategies.DAggerStrategy
    init_args: {probes: 16, radius: 0.3, horizon: 1.5, lead: 0.1}
