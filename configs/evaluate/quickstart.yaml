# Evaluate the quick-start policy on the 60 quick-start starts (paper Sec. III-A metrics, no hand-over).
policy: runs/quickstart
testset: data/cache/testsets/quickstart
out_dir: runs/quickstart/evaluation
# system, problem and hand-over settings come from the run (run.json)
handover: false
