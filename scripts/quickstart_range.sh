#!/usr/bin/env bash
# The quick start's expected output as a range over seeds (README.md): trains the quick start's
# configuration (configs/manutec_r3_fast.yaml) with seeds 0-4 (or the seeds given) into
# runs/quickstart_seed<K>, evaluates each on the 60 quick-start starts without and with the
# hand-over, and prints one line per seed and the range.  Uses the installed .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${TORCHTRAJ_BIN:-.venv/bin}
SEEDS=${*:-0 1 2 3 4}
"$BIN/torchtraj" testset --config configs/testsets/quickstart.yaml --progress false > /dev/null
for k in $SEEDS; do
    run=runs/quickstart_seed$k
    "$BIN/torchtraj" fit --config configs/manutec_r3_fast.yaml --run.run_dir "$run" --seed_everything "$k" \
        --run.progress false --run.logger none > /dev/null 2>&1
    "$BIN/torchtraj" evaluate --config configs/evaluate/quickstart.yaml --policy "$run" --out_dir "$run/evaluation" \
        --progress false > /dev/null
    "$BIN/torchtraj" evaluate --config configs/evaluate/quickstart_handover.yaml --policy "$run" \
        --out_dir "$run/evaluation_handover" --progress false > /dev/null
done
"$BIN/python" - $SEEDS <<'PY'
import json, sys
from pathlib import Path

rows = []
for k in sys.argv[1:]:
    run = Path(f"runs/quickstart_seed{k}")
    plain = json.loads((run / "evaluation" / "summary.json").read_text())["overall"]
    hand = json.loads((run / "evaluation_handover" / "summary.json").read_text())["overall"]
    rows.append((k, plain["successes"], hand["reached"], plain["n"]))
    print(f"seed {k}: success {plain['successes']} of {plain['n']}, reached 1e-3 with the hand-over {hand['reached']}")
print(f"range over seeds {', '.join(r[0] for r in rows)}: success {min(r[1] for r in rows)}-{max(r[1] for r in rows)} "
      f"of {rows[0][3]}, reached {min(r[2] for r in rows)}-{max(r[2] for r in rows)} of {rows[0][3]}")
PY
