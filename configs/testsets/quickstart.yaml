# A small distance-group test set for the README's quick start: 2 starts at each distance
# 0.05, ..., 0.3 from x_0 of the Manutec r3 (12 trajectories).
name: distance_groups
out: data/cache/testsets/quickstart
n_per_group: 2
seed: 0
system: manutec_r3
method: hermite_simpson
intervals: 50
executor: process
progress: true
