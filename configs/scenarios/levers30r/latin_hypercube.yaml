# Equal-budget baseline (related work [7]) with the recommended GP: a Latin hypercube of 30 starts in
# the cube x_0 +/- 0.3 (around the test sets' ball), seeded by the run, instead of the paper's four
# strategies.
strategies:
  - class_path: torchtraj.strategies.LatinHypercubeStrategy
    init_args: {samples: 30, half_width: 0.3}
