# The recommended Manutec r3 configuration (RESULTS.md, "Current results"): the paper's exact GP with
# incremental updates (hyperparameters optimised every 5th trajectory on a seeded subset of 400
# points, the Cholesky factor extended by block updates in between, the exact posterior on all
# points), the paper's QR data filter, training solves with velocity bounds 5 % tighter, and the
# paper's four strategies with the Halton sequence scrambled by the run's seed; 100
# trajectories of 40 points.  Five-seed figures on the report sets: RESULTS.md.  The paper-faithful
# settings stay in manutec_r3_gp.yaml; torchtraj 0.1.0's recommendation in manutec_r3_0_1_0.yaml.
#   torchtraj fit --config configs/manutec_r3.yaml --seed_everything 0
#   torchtraj evaluate --policy runs/manutec_r3 --testset data/cache/testsets/distance_groups_report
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
    velocity_margin: 0.05     # training solves 5 % inside the velocity bounds (the evaluation's box is not)
model:
  class_path: approximators.ExactGP
  init_args:
    lengthscale_lower: 0.5
    kernel: rbf
    refit_every: 5            # hyperparameters optimised every 5th trajectory, block updates in between
    hyper_points: 400         # ... on a seeded subset of 400 points; the posterior uses all of them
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
