# Learning curves (the central result of the learning-quality work): success against the number of
# trajectories for the paper's strategies and the random / quasi-random baselines at equal budget,
# for the exact GP and the deep ensemble, three seeds each (the Halton sequence is scrambled with
# the run's seed, so the GP pipeline has a real seed-to-seed spread).  Each run goes to the largest
# budget once; the policy after each budget is evaluated from the run's per-attempt approximators.
#   torchtraj testset --config configs/testsets/distance_groups.yaml
#   torchtraj testset --config configs/testsets/previous_work.yaml
#   torchtraj study --config configs/study/learning_curves.yaml        (resumable; a larger budget
#                                                                      list continues the runs)
#   torchtraj report --config configs/study/learning_curves_report.yaml
out: results/curves
base_configs:
  gp: configs/manutec_r3_gp.yaml
  gp_incremental: configs/manutec_r3_gp_incremental.yaml   # lever: hyperparameters refitted every 5th trajectory
  ensemble: configs/manutec_r3_ensemble.yaml
scenarios:
  full: configs/scenarios/seeded/full.yaml              # adjoint on ||lambda|| (method.md)
  full_c: configs/scenarios/seeded/full_c.yaml          # adjoint on co-state components
  halton: configs/scenarios/seeded/halton.yaml
  uniform_ball: configs/scenarios/seeded/uniform_ball.yaml
  latin_hypercube: configs/scenarios/seeded/latin_hypercube.yaml
  # levers beyond the paper (RESULTS.md): the DAgger-like fifth strategy, more or re-spaced points
  full_dagger: configs/scenarios/seeded/full_dagger.yaml
  halton_dagger: configs/scenarios/seeded/halton_dagger.yaml
  full_points80: configs/scenarios/seeded/full_points80.yaml
  full_control_spaced: configs/scenarios/seeded/full_control_spaced.yaml
grid:   # blocks in order of priority, so that a partly done study has the most telling cells first
  # the recommended configuration (configs/manutec_r3.yaml = gp_incremental x full_dagger)
  - {scenarios: [full_dagger], approximators: [gp_incremental], seeds: [0, 1, 2]}
  # the four sampling families with the incremental GP (the approximator of the recommended run)
  - {scenarios: [full, halton, uniform_ball, latin_hypercube, full_c], approximators: [gp_incremental],
     seeds: [0, 1, 2]}
  # the four sampling families with the deep ensemble
  - {scenarios: [full, halton, uniform_ball, latin_hypercube], approximators: [ensemble], seeds: [0, 1, 2]}
  # the paper's GP (hyperparameters refitted after every trajectory) and the other levers
  - {scenarios: [full, halton, full_dagger, uniform_ball, halton_dagger, latin_hypercube, full_c],
     approximators: [gp], seeds: [0, 1, 2]}
  - {scenarios: [full_dagger, full_c], approximators: [ensemble], seeds: [0, 1, 2]}
  - {scenarios: [full_points80, full_control_spaced], approximators: [gp], seeds: [0, 1, 2]}
budgets: [10, 20, 30, 60, 100]
evaluations:
  distance_groups:            # Sec. III-A set, no hand-over: success d < 0.15
    testset: data/cache/testsets/distance_groups
    n_plot: 5
  previous_work_lqr_joints:   # Sec. III-C set with the LQR-PI hand-over (joint exit rule): reached 1e-3
    testset: data/cache/testsets/previous_work
    handover: true
    exit_distance: joints
    n_plot: 0
executor: process
workers: 2
