seed_everything: 1
run:
  run_dir: /work/main/results/curves/uniform_ball__ensemble__seed1/run
model:
  class_path: approximators.DeepEnsemble
  init_args:
    n_members: 5
    width: 64
    depth: 3
    activation: silu
    lr: 0.001
    weight_decay: 1.0e-06
    batch_size: 256
    max_epochs: 500
    patience: 50
    val_fraction: 0.1
    warm_start: false
    progress: false
    accelerator: auto
    num_threads: 1
    data_filter: null
    seed: 1
    dtype: float64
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
- class_path: torchtraj.strategies.UniformBallStrategy
  init_args:
    radius: 0.3
    seed: null
    nu_max: 0.7
    name: uniform_ball
data_filter: null
budget: 100
points_per_trajectory: 40
point_spacing: uniform
max_failures: null
simulation: null
handover: configs/handover/manutec_r3_paper.yaml
validation: null
