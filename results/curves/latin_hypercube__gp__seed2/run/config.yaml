seed_everything: 2
run:
  run_dir: /work/main/results/curves/latin_hypercube__gp__seed2/run
model:
  class_path: approximators.ExactGP
  init_args:
    kernel: rbf
    noise_init: 0.0001
    noise_lower: 1.0e-06
    lengthscale_init: 1.0
    lengthscale_lower: 0.5
    lengthscale_prior:
    - 3.0
    - 6.0
    optimizer: lbfgs
    max_iter: 100
    warm_max_iter: 30
    lr: 0.1
    chunk_size: 1000
    data_filter: null
    seed: 2
    dtype: float64
    refit_every: 1
    refit_nll_threshold: null
system:
  class_path: torchtraj.systems.ManutecR3
  init_args:
    load_mass: 0.0
problem: null
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 50
    ipopt_options: null
strategies:
- class_path: torchtraj.strategies.LatinHypercubeStrategy
  init_args:
    samples: 30
    half_width: 0.3
    seed: null
    nu_max: 0.7
    name: latin_hypercube
data_filter: null
budget: 30
points_per_trajectory: 40
point_spacing: uniform
max_failures: null
simulation: null
handover: configs/handover/manutec_r3_paper.yaml
validation: null
