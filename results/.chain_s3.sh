#!/bin/bash
# session 3: wait until the ensemble block (block 3) of phase A is done, stop phase A, run phase B
cd /work/wt/study
cells="full halton uniform_ball latin_hypercube"
while true; do
  n=0; for s in $cells; do for k in 0 1 2; do [ -f /work/main/results/curves/${s}__ensemble__seed$k/cell.json ] && n=$((n+1)); done; done
  [ $n -ge 12 ] && break
  pgrep -f "torchtraj study --config configs/study/learning_curves.yaml --budgets \[10, 20, 30\]" >/dev/null || break
  sleep 30
done
pkill -f "torchtraj study --config configs/study/learning_curves.yaml --budgets \[10, 20, 30\]"; sleep 10
echo "phase B start $(date)"
PYTHONPATH=/work/wt/study nice -n 10 /work/main/.venv/bin/python -m torchtraj study --config configs/study/learning_curves.yaml \
  --grid '[{scenarios: [full_dagger, full, halton], approximators: [gp_incremental], seeds: [0, 1, 2]}, {scenarios: [uniform_ball, latin_hypercube], approximators: [gp_incremental], seeds: [0, 1, 2]}]' \
  --budgets "[10, 20, 30, 60, 100]" --out /work/main/results/curves
echo "phase B end $(date)"
