#!/usr/bin/env bash
# Pack the run directories of the committed studies (trajectories, approximators, checkpoints: what
# git does not keep) into one tarball with a SHA-256 manifest, for sharing or archiving:
#   bash scripts/pack_results.sh [OUT_DIR]     (default: dist/results)
# Unpack at the repository root (`tar -xzf results_runs.tar.gz`) and check with
# `sha256sum -c results_runs.sha256`.  Without the archive, the studies' commands in RESULTS.md make
# the run directories again.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-dist/results}
mkdir -p "$out"
find results -type d -name run -prune -print | sort > "$out/run_dirs.txt"
if [ ! -s "$out/run_dirs.txt" ]; then
    echo "pack_results: no run directories under results/" >&2
    exit 1
fi
find $(cat "$out/run_dirs.txt") -type f | sort > "$out/files.txt"
xargs -d '\n' sha256sum < "$out/files.txt" > "$out/results_runs.sha256"
tar -czf "$out/results_runs.tar.gz" -T "$out/files.txt"
echo "pack_results: $(wc -l < "$out/files.txt") files of $(wc -l < "$out/run_dirs.txt") run directories -> $out/results_runs.tar.gz"
