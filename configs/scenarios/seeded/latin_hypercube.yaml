# Baseline (related work [7]): Latin hypercubes of 30 points in the cube x_0 +/- 0.3 (the cube around
# the test sets' ball), seeded by the run.  Overlay on a manutec_r3_*.yaml config.
strategies:
  - class_path: torchtraj.strategies.LatinHypercubeStrategy
    init_args: {samples: 30, half_width: 0.3}
