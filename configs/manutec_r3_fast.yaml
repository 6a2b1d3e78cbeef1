# The fast Manutec r3 configuration: configs/manutec_r3.yaml with 30 trajectories instead of 100
# (about 20 s on this 2-core machine; over seeds 0-2 88 % success and 85 % reach with the hand-over,
# RESULTS.md).  The README's quick start trains it.
#   torchtraj fit --config configs/manutec_r3_fast.yaml
#   torchtraj evaluate --policy runs/manutec_r3_fast --testset data/cache/testsets/distance_groups
seed_everything: 0
run:
  run_dir: runs/manutec_r3_fast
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
