# As manutec_r3_gp.yaml, with incremental GP updates: the hyperparameters are kept for 5
# trajectories (the Cholesky factor grows by block updates) and refitted on the 5th, or earlier when
# the marginal likelihood per point degrades.  A lever of the learning-curve study (speed against
# success, RESULTS.md).
seed_everything: 0
run:
  run_dir: runs/manutec_r3_gp_incremental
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
    init_args: {mu: 0.3}
budget: 30
points_per_trajectory: 40
