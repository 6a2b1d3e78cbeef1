# A tiny robustness sweep on the double integrator (the tests run it; a real study names its runs and
# the Manutec r3 test set): measurement noise at a 20 Hz control rate, with the hand-over.
#   torchtraj robustness --config configs/robustness/double_integrator_tiny.yaml
policies: [runs/double_integrator_gp]
testset: data/cache/testsets/double_integrator_tiny
out_dir: runs/robustness/double_integrator_tiny
perturbation: noise            # plant (with parameter), sample_time, delay, noise or disturbance
magnitudes: [0.0, 0.01, 0.1]   # standard deviations of the measured state
# base conditions shared by every point of the sweep
sample_time: 0.05              # control rate 20 Hz, zero-order hold
max_step: 0.05                 # RK4 substeps of the plant inside a sample
delay: 0                       # whole samples
noise_seed: 0
handover: true
handover_horizon: 5.0
margin_level: 0.95             # margin: the largest magnitude with reach >= 95 %
