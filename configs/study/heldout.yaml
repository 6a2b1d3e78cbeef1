# The held-out, five-seed study (RESULTS.md, "Current results"): the recommended configuration and
# the paper's ablations over seeds 0-4, every run evaluated on the report sets (drawn once with
# seeds 100 / 101, used for nothing but the figures reported; the choice was made on the
# selection sets, configs/study/levers30.yaml).  One run per cell goes to 100 trajectories; the policy after 30 (the
# paper's budget, configs/manutec_r3_fast.yaml) and after 100 (configs/manutec_r3.yaml) is
# evaluated from the run's per-attempt approximators.
#   torchtraj testset --config configs/testsets/distance_groups.yaml        (and previous_work,
#   torchtraj testset --config configs/testsets/distance_groups_report.yaml  previous_work_report)
#   torchtraj study --config configs/study/heldout.yaml      (resumable: run it again to continue)
#   .venv/bin/python scripts/seed_table.py results/heldout   (the tables with their statistics)
out: results/heldout
base_configs:
  recommended: configs/manutec_r3.yaml
scenarios:
  full: configs/scenarios/heldout/full.yaml
  noAdj: configs/scenarios/heldout/noAdj.yaml
  noSens: configs/scenarios/heldout/noSens.yaml
  noSim: configs/scenarios/heldout/noSim.yaml
  noHalt: configs/scenarios/heldout/noHalt.yaml
  halton: configs/scenarios/seeded/halton.yaml
  uniform_ball: configs/scenarios/seeded/uniform_ball.yaml
grid:   # in order of priority: a partly done study has the headline first
  - {scenarios: [full], approximators: [recommended], seeds: [0, 1, 2, 3, 4]}
budgets: [30, 100]
evaluations:   # the report sets only (the selection-set figures at 30 come from configs/study/levers30.yaml)
  distance_groups_report:       # report set (seed 100): success d < 0.15, no box exit
    testset: data/cache/testsets/distance_groups_report
    n_plot: 0
  previous_work_report_lqr_joints:  # report set (seed 101): reached 1e-3 with the LQR-PI hand-over, exit
    testset: data/cache/testsets/previous_work_report   # measured on the joints
    handover: true
    exit_distance: joints
    n_plot: 0
  previous_work_report_fast_integral:  # the same with the faster integral action (the hand-over lever of
    testset: data/cache/testsets/previous_work_report   # configs/handover/manutec_r3_fast_integral.yaml)
    handover: true
    handover_settings: configs/handover/manutec_r3_fast_integral.yaml
    n_plot: 0
executor: process
workers: 2
