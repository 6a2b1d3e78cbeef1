policies: {seed0: results/heldout/full__recommended__seed0/run, seed1: results/heldout/full__recommended__seed1/run, seed2: results/heldout/full__recommended__seed2/run, seed3: results/heldout/full__recommended__seed3/run, seed4: results/heldout/full__recommended__seed4/run}
testset: data/cache/testsets/previous_work_report
out_dir: results/robustness/load_paper
perturbation: plant
parameter: load_mass
magnitudes: [0.0, 2.0, 5.0, 8.0, 10.0, 15.0]
sample_time: 0.001
delay: 1
noise_std: 1.0e-4
noise_seed: 0
max_step: 0.001
handover: true
handover_settings: {exit_distance: joints}
budget: 100
