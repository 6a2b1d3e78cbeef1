# The quick start's test set: 10 starts at each distance 0.05, 0.1, ..., 0.3 from x_0 of the
# Manutec r3 (60 trajectories; the paper's set, configs/testsets/distance_groups.yaml, has 50 per group).
name: distance_groups
out: data/cache/testsets/quickstart
n_per_group: 10
seed: 0
system: manutec_r3
system_config: {load_mass: 0.0}
method: hermite_simpson
intervals: 50
degree: 3
ipopt_options: {tol: 1.0e-8, max_iter: 1000}
executor: process
progress: true
