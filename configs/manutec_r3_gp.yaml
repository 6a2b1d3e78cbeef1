# The paper's headline run: Manutec r3, exact GP, all four strategies (scenario "full"),
# 30 trajectories.  Swap the approximator with manutec_r3_mc_dropout.yaml or
# manutec_r3_ensemble.yaml; drop a strategy with an overlay from configs/scenarios/.
seed_everything: 0
run:
  run_dir: runs/manutec_r3_gp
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
    lengthscale_lower: 0.5   # standardised inputs; see RESULTS.md (short lengthscales interpolate bang-bang data uselessly)
    kernel: rbf
strategies:   # take turns in this order (method.md defaults: mu 0.1, Halton mu 0.3)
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
# the paper's hand-over weights and radii, recorded in run.json for evaluations with hand-over
handover: configs/handover/manutec_r3_paper.yaml
