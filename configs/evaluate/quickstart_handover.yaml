# Evaluate the quick-start policy on the 60 quick-start starts with the run's LQR-PI hand-over near
# the goal (paper Sec. III-C), the exit from the PI region measured on the joints (the literal
# state-norm exit ends every run): the rate is "reached 1e-3".
policy: runs/quickstart
testset: data/cache/testsets/quickstart
out_dir: runs/quickstart/evaluation_handover
# system, problem and hand-over settings come from the run (run.json)
handover: true
exit_distance: joints
