seed_everything: 4
run:
  run_dir: /work/main/results/levers30r/points80__fast__seed4/run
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
    seed: 4
    dtype: float64
    refit_every: 5
    refit_nll_threshold: null
    mll: dense
    hyper_points: 400
system:
  class_path: torchtraj.systems.ManutecR3
  init_args:
    load_mass: 0.0
    link_scale: 1.0
problem: null
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 50
    ipopt_options: null
    velocity_margin: 0.05
strategies:
- class_path: torchtraj.strategies.AdjointStrategy
  init_args:
    nu_max: 0.7
    mu: 0.1
    peak_prominence: 0.1
    signal: norm
    name: adjoint
- class_path: torchtraj.strategies.SensitivityStrategy
  init_args:
    nu_max: 0.7
    mu: 0.1
    grid_points: 15
    delta_t: 0.05
    eps: 1.0e-06
    peak_prominence: 0.1
    name: sensitivity
- class_path: torchtraj.strategies.SimulationStrategy
  init_args:
    nu_max: 0.7
    mu: 0.1
    grid_points: 200
    peak_prominence: 0.1
    name: simulation
- class_path: torchtraj.strategies.HaltonStrategy
  init_args:
    mu: 0.3
    start_index: 1
    nu_max: 0.7
    scramble: true
    seed: null
    name: halton
data_filter: null
budget: 30
points_per_trajectory: 80
point_spacing: uniform
max_failures: null
simulation: null
handover:
  Q_x:
  - 80.0
  - 350.0
  - 100.0
  - 0.0
  - 0.0
  - 0.0
  Q_u:
  - 1.0
  - 1.0
  - 1.0
  Q_i:
  - 10.0
  - 4500.0
  - 800.0
  c_in: 0.15
  c_out: 0.6
  exit_distance: state
  on_exit: fail
  joint_indices: null
validation: null
