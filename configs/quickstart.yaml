# The README's quick start: the paper's exact-GP configuration (configs/manutec_r3_gp.yaml)
# with scenario noSens (adjoint, simulation, Halton), 30 trajectories; it succeeded from 268 of
# 300 test starts in an earlier study.  The lead sets the recommended configuration here.
seed_everything: 0
run:
  run_dir: runs/quickstart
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
    lengthscale_lower: 0.5   # standardised inputs (short lengthscales interpolate bang-bang data uselessly)
    kernel: rbf
strategies:   # scenario noSens: take turns in this order
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.SimulationStrategy
    init_args: {mu: 0.1}
  - class_path: torchtraj.strategies.HaltonStrategy
    init_args: {mu: 0.3}
budget: 30
points_per_trajectory: 40
# the paper's hand-over weights and radii, recorded in run.json for evaluations with hand-over
handover: configs/handover/manutec_r3_paper.yaml
