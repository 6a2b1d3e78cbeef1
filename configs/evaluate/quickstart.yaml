# Evaluate the quick-start policy on the quick-start test set (paper Sec. III-A metrics).
policy: runs/quickstart
testset: data/cache/testsets/quickstart
out_dir: runs/quickstart/evaluation
# system, problem and hand-over settings come from the run (run.json)
handover: false
