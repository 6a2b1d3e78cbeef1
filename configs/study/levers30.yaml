# Levers at the paper's budget of 30 trajectories, seeds 0-4, on the selection sets only (RESULTS.md,
# "Current results": the recommended configuration is chosen here, never on the report sets).
#   torchtraj study --config configs/study/levers30.yaml      (resumable)
#   .venv/bin/python scripts/seed_table.py results/levers30 --reference base
out: results/levers30
base_configs:
  fast010: configs/manutec_r3_fast_0_1_0.yaml
scenarios:
  base: configs/scenarios/levers/base.yaml
  margin05: configs/scenarios/levers/margin05.yaml
  margin05_hyper400: configs/scenarios/levers/margin05_hyper400.yaml
  margin05_pchol: configs/scenarios/levers/margin05_pchol.yaml
grid:
  - {scenarios: [margin05, base], approximators: [fast010], seeds: [0, 1, 2, 3, 4]}
  - {scenarios: [margin05_hyper400], approximators: [fast010], seeds: [0, 1, 2, 3, 4]}
  # the pivoted-Cholesky filter: seed 0 only (24.7 % success; not continued)
  - {scenarios: [margin05_pchol], approximators: [fast010], seeds: [0]}
evaluations:
  distance_groups:              # selection set, Sec. III-A: success d < 0.15, no box exit
    testset: data/cache/testsets/distance_groups
    n_plot: 0
  previous_work_lqr_joints:     # selection set, Sec. III-C: reached 1e-3 with the run's LQR-PI hand-over, exit
    testset: data/cache/testsets/previous_work   # measured on the joints (the state-norm exit fails every run)
    handover: true
    exit_distance: joints
    n_plot: 0
executor: process
workers: 2
