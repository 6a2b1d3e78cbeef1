# The paper's 300-trajectory test set (Sec. III-A): 50 starts at each distance
# 0.05, 0.1, ..., 0.3 from x_0 of the Manutec r3.  Arguments of
# torchtraj.ocp.testsets.generate_testset; rerunning skips stored trajectories.
name: distance_groups
out: data/cache/testsets/distance_groups
n_per_group: 50
seed: 0
system: manutec_r3
system_config: {load_mass: 0.0}
method: hermite_simpson
intervals: 50
degree: 3
ipopt_options: {tol: 1.0e-8, max_iter: 1000}
executor: process   # serial | process | ray (pip install 'torchtraj[ray]')
workers: null       # default: CPU count
progress: true
