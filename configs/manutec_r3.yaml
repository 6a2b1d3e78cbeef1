# The recommended Manutec r3 configuration (RESULTS.md, "Learning quality"): the paper's exact GP
# with incremental updates (hyperparameters kept for 5 trajectories, the Cholesky factor extended by
# block updates) and the paper's four strategies with the Halton sequence scrambled by the run's
# seed, 100 trajectories of 40 points.  Over seeds 0-2 it succeeds from 98.9 % of the 300
# distance-group starts and reaches 1e-3 with the hand-over from 99.5 % of the 200 previous-work
# starts (a few minutes per run).  The paper-faithful settings stay in manutec_r3_gp.yaml.
#   torchtraj fit --config configs/manutec_r3.yaml
#   torchtraj evaluate --policy runs/manutec_r3 --testset data/cache/testsets/distance_groups
seed_everything: 0
run:
  run_dir: runs/manutec_r3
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
budget: 100
points_per_trajectory: 40
