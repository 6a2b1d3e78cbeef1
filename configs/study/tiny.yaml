# A 2 x 2 grid of tiny scenarios on the double integrator (exercises the study machinery;
# the test suite runs it).  First: torchtraj testset --config configs/testsets/double_integrator_tiny.yaml
out: runs/study_tiny
base_configs:
  gp: configs/double_integrator_gp.yaml
  mc_dropout: configs/double_integrator_mc_dropout.yaml
scenarios:
  full: configs/scenarios/full.yaml
  noSim: configs/scenarios/noSim.yaml
grid:
  - {scenarios: [full, noSim], approximators: [gp, mc_dropout], seeds: [0]}
evaluations:
  distance_groups:
    testset: data/cache/testsets/double_integrator_tiny
    system: double_integrator
    n_plot: 2
fit_overrides: {budget: 2}
executor: process
workers: 2
