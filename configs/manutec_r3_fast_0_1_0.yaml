# torchtraj 0.1.0's fast Manutec r3 configuration (30 trajectories), kept as the base of the lever
# study (configs/study/levers30.yaml): the incremental exact GP on all points, the QR filter, the
# problem's own bounds in the training solves.
#   torchtraj fit --config configs/manutec_r3_fast_0_1_0.yaml --seed_everything 0
seed_everything: 0
run:
  run_dir: runs/manutec_r3_fast_0_1_0
system:
  class_path: torchtraj.systems.ManutecR3
  init_args:
    load_mass: 0.0
solver:
  class_path: torchtraj.learning.HermiteSimpson
  init_args:
    intervals: 50
model:
  class_path: approximators.ExactGP
  init_args:
    lengthscale_lower: 0.5
    kernel: rbf
    refit_every: 5
handover: configs/handover/manutec_r3_paper.yaml
strategies:
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SensitivityStrategy
    init_args: {mu: 0.1, grid_points: 15, delta_t: 0.05, eps: 1.0e-6}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1, grid_points: 200}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3, scramble: true}
budget: 30
points_per_trajectory: 40
