# A 6-trajectory distance-group test set on the double integrator (tests, tiny studies).
name: distance_groups
out: data/cache/testsets/double_integrator_tiny
n_per_group: 1
seed: 0
system: double_integrator
method: hermite_simpson
intervals: 20
executor: serial
progress: false
