# What raises success at 30 trajectories (issue: policies that reach the goal).  Every lever is
# measured on its own against the seeded baseline (full with a scrambled Halton sequence), three
# seeds each, on the 300-start distance-group set.
#   torchtraj testset --config configs/testsets/distance_groups.yaml
#   torchtraj study --config configs/study/levers.yaml          (resumable)
#   torchtraj report --config configs/study/levers_report.yaml
out: results/levers
base_configs:
  gp: configs/manutec_r3_gp.yaml
  ensemble: configs/manutec_r3_ensemble.yaml
scenarios:
  full: configs/scenarios/seeded/full.yaml
  full_dagger: configs/scenarios/seeded/full_dagger.yaml
  halton_dagger: configs/scenarios/seeded/halton_dagger.yaml
  full_points80: configs/scenarios/seeded/full_points80.yaml
  full_control_spaced: configs/scenarios/seeded/full_control_spaced.yaml
  halton: configs/scenarios/seeded/halton.yaml
grid:
  - {scenarios: [full, full_dagger, halton_dagger, halton], approximators: [gp], seeds: [0, 1, 2]}
  # second stage (run after the first): the other levers
  - {scenarios: [full_points80, full_control_spaced], approximators: [gp], seeds: [0, 1, 2]}
evaluations:
  distance_groups:
    testset: data/cache/testsets/distance_groups
    n_plot: 5
executor: process
workers: 2
