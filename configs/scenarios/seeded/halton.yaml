# Baseline: Halton starts only (scrambled with the run's seed), x_0 + 0.3 h / ||h||: the
# quasi-random part of the paper's method on its own.  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
