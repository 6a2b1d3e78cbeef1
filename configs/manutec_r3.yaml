# The recommended Manutec r3 configuration (RESULTS.md, "Learning quality"): a deep ensemble of 5
# MLPs trained on 30 optimal trajectories from Latin-hypercube start states in the cube x_0 +/- 0.3
# (seeded by the run).  Over seeds 0-2 it had the best mean success (92 % of the 300 distance-group
# starts) and reach-1e-3 with the hand-over (93 % of 200), and the smallest spread, of every
# configuration measured with three seeds at 30 trajectories.  A run takes about 5 minutes on one
# core; configs/manutec_r3_fast.yaml (incremental GP + the paper's strategies + DAgger, 89 % / 86 %)
# takes 27 s.  The paper-faithful settings stay in manutec_r3_gp.yaml.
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
  class_path: approximators.DeepEnsemble
  init_args:
    n_members: 5
    max_epochs: 500
    patience: 50
strategies:
  - class_path: torchtraj.strategies.LatinHypercubeStrategy
    init_args: {samples: 30, half_width: 0.3}
budget: 30
points_per_trajectory: 40
handover: configs/handover/manutec_r3_paper.yaml
