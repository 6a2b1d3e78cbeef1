# Baseline: starts drawn uniformly from the ball of radius 0.3 around x_0 (the test sets' region),
# seeded by the run.  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.UniformBallStrategy
    init_args: {radius: 0.3}
