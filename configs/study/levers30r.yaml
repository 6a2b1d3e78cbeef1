# Levers at the paper's budget of 30 trajectories on the recommended configuration, seeds 0-4, on the
# selection sets only (the report sets choose nothing): velocity margins 10 % and 20 %, 80 points per
# trajectory, the Latin-hypercube baseline at equal budget (with the GP and with the deep ensemble),
# and, on the same runs, the paper's
# hand-over against one with a faster integral action (configs/handover/manutec_r3_fast_integral.yaml).
#   torchtraj study --config configs/study/levers30r.yaml      (resumable)
#   .venv/bin/python scripts/seed_table.py results/levers30r --reference base
out: results/levers30r
base_configs:
  fast: configs/manutec_r3_fast.yaml
  ensemble: configs/manutec_r3_ensemble.yaml   # deep ensemble of 5 MLPs (0.1.0's best at 30 on Latin-hypercube starts)
scenarios:
  base: configs/scenarios/levers30r/base.yaml
  margin10: configs/scenarios/levers30r/margin10.yaml
  margin20: configs/scenarios/levers30r/margin20.yaml
  points80: configs/scenarios/levers30r/points80.yaml
  latin_hypercube: configs/scenarios/levers30r/latin_hypercube.yaml
grid:   # in order of priority: a partly done study has the comparison with the base first
  - {scenarios: [base, margin10], approximators: [fast], seeds: [0, 1, 2, 3, 4]}
  - {scenarios: [latin_hypercube, points80], approximators: [fast], seeds: [0, 1, 2, 3, 4]}
  - {scenarios: [latin_hypercube], approximators: [ensemble], seeds: [0, 1, 2, 3, 4]}
  - {scenarios: [margin20], approximators: [fast], seeds: [0, 1, 2, 3, 4]}   # after margin10 fell to 53 %
evaluations:
  distance_groups:              # selection set, Sec. III-A: success d < 0.15, no box exit
    testset: data/cache/testsets/distance_groups
    n_plot: 0
  previous_work_lqr_joints:     # selection set, Sec. III-C: reached 1e-3 with the run's (the paper's)
    testset: data/cache/testsets/previous_work   # LQR-PI hand-over, exit measured on the joints
    handover: true
    exit_distance: joints
    n_plot: 0
  previous_work_fast_integral:  # the same with the faster integral action (Q_i ten times the paper's)
    testset: data/cache/testsets/previous_work
    handover: true
    handover_settings: configs/handover/manutec_r3_fast_integral.yaml
    n_plot: 0
executor: process
workers: 2
