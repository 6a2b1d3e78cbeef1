# The report set of the distance-group design (the held-out protocol, RESULTS.md): 50 starts at each
# distance 0.05, ..., 0.3 from x_0 of the Manutec r3, drawn with seed 100 instead of 0.  Nothing is
# chosen on it: headline figures only.  Arguments of torchtraj.ocp.testsets.generate_testset.
name: distance_groups_report
design: distance_groups
out: data/cache/testsets/distance_groups_report
n_per_group: 50
seed: 100
system: manutec_r3
system_config: {load_mass: 0.0}
method: hermite_simpson
intervals: 50
degree: 3
ipopt_options: {tol: 1.0e-8, max_iter: 1000}
executor: process   # serial | process | ray (pip install 'torchtraj[ray]')
workers: null       # default: CPU count
progress: true
