# The report set of the previous-work design (the held-out protocol, RESULTS.md): 200 starts at
# distances uniform in [0.1, 0.3] from x_0 of the Manutec r3, drawn with seed 101 instead of 1.
# Nothing is chosen on it: headline figures only.
name: previous_work_report
design: previous_work
out: data/cache/testsets/previous_work_report
n_total: 200
seed: 101
system: manutec_r3
system_config: {load_mass: 0.0}
method: hermite_simpson
intervals: 50
degree: 3
ipopt_options: {tol: 1.0e-8, max_iter: 1000}
executor: process   # serial | process | ray (pip install 'torchtraj[ray]')
workers: null
progress: true
