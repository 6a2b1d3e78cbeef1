# The paper's ablations at its budget of 30 trajectories, seeded (RESULTS.md, "Current results"):
# the recommended approximator with all four strategies (full), without each one, and the
# quasi-random / random baselines at equal budget, seeds 0-4, evaluated on the report sets.
#   torchtraj study --config configs/study/ablations30.yaml   (resumable)
out: results/ablations30
base_configs:
  fast: configs/manutec_r3_fast.yaml
scenarios:
  full: configs/scenarios/heldout/full.yaml
  noAdj: configs/scenarios/heldout/noAdj.yaml
  noSens: configs/scenarios/heldout/noSens.yaml
  noSim: configs/scenarios/heldout/noSim.yaml
  noHalt: configs/scenarios/heldout/noHalt.yaml
  halton: configs/scenarios/seeded/halton.yaml
  uniform_ball: configs/scenarios/seeded/uniform_ball.yaml
grid:
  - {scenarios: [noAdj, noSens, noSim, noHalt, halton, uniform_ball], approximators: [fast], seeds: [0, 1, 2, 3, 4]}
evaluations:
  distance_groups_report:
    testset: data/cache/testsets/distance_groups_report
    n_plot: 0
  previous_work_report_lqr_joints:  # reached 1e-3 with the hand-over, exit measured on the joints
    testset: data/cache/testsets/previous_work_report
    handover: true
    exit_distance: joints
    n_plot: 0
executor: process
workers: 2
