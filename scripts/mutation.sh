#!/usr/bin/env bash
# Mutation testing of the method's core packages with mutmut (slow: hours for everything on 2 cores;
# not part of CI).  Configuration: [tool.mutmut] in pyproject.toml; scores: docs/mutation.md.
#
#   scripts/mutation.sh                      # every listed package
#   scripts/mutation.sh strategies filters   # some of them
#   scripts/mutation.sh --results            # what survived (after a run)
#
# Packages: strategies, filters, evaluation, simulation, trajectory.  Each mutant runs only the tests
# (of the fast files named in pyproject.toml) that exercise the mutated function.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-$(command -v python)}"
MUTMUT="$(dirname "$PYTHON")/mutmut"
export PYTHONPATH=  # mutmut puts its mutated copy (mutants/) first on the path itself
declare -A GLOB=(
  [strategies]="torchtraj.strategies.*"
  [filters]="approximators.filters.*"
  [evaluation]="torchtraj.evaluation.*"
  [simulation]="torchtraj.simulation.*"
  [trajectory]="torchtraj.ocp.trajectory.*"
)
if [[ "${1:-}" == "--results" ]]; then
  exec "$MUTMUT" results
fi
# A mutant that makes a test crawl (a step-size rule broken) outlives mutmut's timeout on this
# machine: stop workers running longer than MUTATION_HANG_S seconds (they count as killed).
hang="${MUTATION_HANG_S:-300}"
(
  while sleep 20; do
    ps -eo pid=,etimes=,args= | awk -v lim="$hang" '$3 == "mutmut:" && $2 > lim {print $1, $4}' |
      while read -r pid name; do echo "stopping hung mutant $name after ${hang} s" >&2; kill -9 "$pid"; done
  done
) &
watchdog=$!
trap 'kill "$watchdog" 2>/dev/null' EXIT
packages=("$@")
[[ ${#packages[@]} -eq 0 ]] && packages=(strategies filters evaluation simulation trajectory)
for p in "${packages[@]}"; do
  [[ -n "${GLOB[$p]:-}" ]] || { echo "unknown package $p (one of ${!GLOB[*]})" >&2; exit 2; }
  echo "== mutating $p (${GLOB[$p]})"
  OMP_NUM_THREADS=1 TORCHTRAJ_TEST_THREADS=1 nice "$MUTMUT" run --max-children "${MUTATION_JOBS:-2}" "${GLOB[$p]}"
  "$PYTHON" scripts/mutation_status.py save  # keep the verdicts: a changed test file makes mutmut forget them
done
"$MUTMUT" results
