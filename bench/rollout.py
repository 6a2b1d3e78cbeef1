"""The learning loop's rollout (the simulation strategy's closed-loop simulation) for a Manutec r3 GP policy.

    .venv/bin/python bench/rollout.py                         # this tree
    .venv/bin/python bench/rollout.py --root /tmp/before      # another checkout (e.g. a git worktree)

Loads the policy of a learning run (default ``results/heldout/full__recommended__seed0/run``) and times
:func:`torchtraj.learning.context.make_rollout` as :class:`~torchtraj.strategies.SimulationStrategy` calls
it: one start ``x_ref(0)`` of a stored trajectory, a grid of ``--grid`` points (200, the strategy's
default) over the trajectory, the tolerances of :class:`~torchtraj.learning.context.StrategySimulation`;
then one batch of ``--batch`` starts (the first points of that many trajectories) on the first one's grid.
Prints the median wall time per rollout and per batched right-hand-side evaluation (``n_calls`` of the
same simulation), and a digest of the states so that two trees can be compared for identical results.
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", type=Path, default=_ROOT, help="the source tree to import torchtraj from")
    p.add_argument("--run", type=Path, default=_ROOT / "results/heldout/full__recommended__seed0/run")
    p.add_argument("--grid", type=int, default=200, help="grid points of a rollout")
    p.add_argument("--starts", type=int, default=8, help="single-start rollouts (distinct trajectories)")
    p.add_argument("--repeats", type=int, default=3, help="timed repetitions of every rollout")
    p.add_argument("--batch", type=int, default=32, help="starts of the batched rollout (0: none)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    return p.parse_args()


def main() -> None:
    args = _parse()
    # the project root first: bench/approximators.py would shadow the approximators package
    sys.path.insert(0, str(args.root.resolve()))
    import numpy as np
    import torch

    import torchtraj
    from torchtraj.learning.context import StrategySimulation, make_rollout
    from torchtraj.ocp.store import TrajectoryStore
    from torchtraj.simulation import LearnedPolicy, simulate

    torch.set_num_threads(args.threads)
    policy = torchtraj.load_policy(args.run)
    system, box, settings = policy.system, policy.problem.control_box, StrategySimulation()
    rollout = make_rollout(system, policy.approximator, box, settings)
    store = TrajectoryStore(args.run / "trajectories", read_only=True)
    keys = [k for k in store.keys() if store.status(k)[0]]
    samples = [store.read(k).sample(args.grid)[:2] for k in keys[:max(args.starts, args.batch)]]
    print(f"torchtraj from {Path(torchtraj.__file__).parent}; run {args.run}; {len(keys)} trajectories; "
          f"grid {args.grid}; rtol {settings.rollout_rtol:g}, atol {settings.rollout_atol:g}; "
          f"{torch.get_num_threads()} thread(s)")

    def calls(x0: np.ndarray, t: np.ndarray) -> int:
        """``n_calls`` of the simulation ``rollout(x0, t)`` runs (the same arguments as make_rollout)."""
        x0 = torch.as_tensor(np.atleast_2d(x0), dtype=torch.float64)
        result = simulate(system, LearnedPolicy(policy.approximator, box), x0, float(t[-1]),
                          torch.as_tensor(t, dtype=torch.float64), rtol=settings.rollout_rtol,
                          atol=settings.rollout_atol)
        return result.n_calls

    def timed(x0: np.ndarray, t: np.ndarray) -> tuple[float, np.ndarray]:
        best = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            x = rollout(x0, t)
            best.append(time.perf_counter() - t0)
        return statistics.median(best), x

    digest = hashlib.sha256()
    per_rollout, per_call, n_calls = [], [], []
    for t, x_ref in samples[:args.starts]:
        seconds, x = timed(np.asarray(x_ref[0]), t)
        digest.update(np.ascontiguousarray(x).tobytes())
        n = calls(x_ref[0], t)
        per_rollout.append(seconds)
        per_call.append(seconds / n)
        n_calls.append(n)
    print(f"single start ({len(per_rollout)} starts x {args.repeats}): median "
          f"{1e3 * statistics.median(per_rollout):.1f} ms per rollout, "
          f"{1e3 * statistics.median(per_call):.3f} ms per right-hand-side evaluation "
          f"(median {statistics.median(n_calls):.0f} evaluations)")
    if args.batch:
        t = samples[0][0]
        starts = np.stack([np.asarray(x_ref[0]) for _, x_ref in samples[:args.batch]])
        seconds, x = timed(starts, t)
        digest.update(np.ascontiguousarray(x).tobytes())
        n = calls(starts, t)
        print(f"batch of {len(starts)} (x {args.repeats}): median {1e3 * seconds:.1f} ms per rollout "
              f"({1e3 * seconds / len(starts):.2f} ms per start), {1e3 * seconds / n:.3f} ms per batched "
              f"right-hand-side evaluation ({n} evaluations)")
    print(f"states digest {digest.hexdigest()[:16]}")


if __name__ == "__main__":
    main()
