"""The learning loop's rollout (the simulation strategy's closed-loop simulation) for a Manutec r3 GP policy.

    .venv/bin/python bench/rollout.py                            # this tree
    .venv/bin/python bench/rollout.py --root /tmp/before         # another checkout (e.g. a git worktree)
    .venv/bin/python bench/rollout.py --compare /tmp/before      # both, rollout by rollout in turn

Loads the policy of a learning run (default ``results/heldout/full__recommended__seed0/run``) and times
:func:`torchtraj.learning.context.make_rollout` as :class:`~torchtraj.strategies.SimulationStrategy` calls
it: one start ``x_ref(0)`` of a stored trajectory, a grid of ``--grid`` points (200, the strategy's
default) over the trajectory, the tolerances of :class:`~torchtraj.learning.context.StrategySimulation`;
then one batch of ``--batch`` starts (the first points of that many trajectories) on the first one's grid.
Prints the median wall time per rollout and per batched right-hand-side evaluation (``n_calls`` of the
same simulation), and a digest of the states so that two trees can be compared for identical results.

``--compare OTHER`` runs this tree and ``OTHER`` in two worker processes and alternates between them
rollout by rollout (the order swapped every round), so that a load that changes over minutes on a
shared machine falls on both alike; it prints both medians and their ratio.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", type=Path, default=_ROOT, help="the source tree to import torchtraj from")
    p.add_argument("--compare", type=Path, default=None, help="a second source tree, timed in turn with --root")
    p.add_argument("--run", type=Path, default=_ROOT / "results/heldout/full__recommended__seed0/run")
    p.add_argument("--grid", type=int, default=200, help="grid points of a rollout")
    p.add_argument("--starts", type=int, default=8, help="single-start rollouts (distinct trajectories)")
    p.add_argument("--repeats", type=int, default=3, help="timed repetitions of every rollout")
    p.add_argument("--batch", type=int, default=32, help="starts of the batched rollout (0: none)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)  # a worker of --compare
    return p.parse_args()


class Rollouts:
    """The run's policy, starts and grids, and the rollouts to time (in the tree ``args.root``)."""

    def __init__(self, args: argparse.Namespace):
        # the project root first: bench/approximators.py would shadow the approximators package
        sys.path.insert(0, str(args.root.resolve()))
        import numpy as np
        import torch

        import torchtraj
        from torchtraj.learning.context import StrategySimulation, make_rollout
        from torchtraj.ocp.store import TrajectoryStore
        from torchtraj.simulation import LearnedPolicy, simulate

        torch.set_num_threads(args.threads)
        self.np, self.torch, self.simulate, self.LearnedPolicy = np, torch, simulate, LearnedPolicy
        policy = torchtraj.load_policy(args.run)
        self.system, self.approximator, self.box = policy.system, policy.approximator, policy.problem.control_box
        self.settings = StrategySimulation()
        self.rollout = make_rollout(self.system, self.approximator, self.box, self.settings)
        store = TrajectoryStore(args.run / "trajectories", read_only=True)
        keys = [k for k in store.keys() if store.status(k)[0]]
        samples = [store.read(k).sample(args.grid)[:2] for k in keys[:max(args.starts, args.batch)]]
        # case i < starts: one start; case -1: the batch
        self.cases = {i: (np.asarray(x_ref[0]), t) for i, (t, x_ref) in enumerate(samples[:args.starts])}
        if args.batch:
            self.cases[-1] = (np.stack([np.asarray(x_ref[0]) for _, x_ref in samples[:args.batch]]), samples[0][0])
        self.header = (f"torchtraj from {Path(torchtraj.__file__).parent}; run {args.run}; {len(keys)} trajectories; "
                       f"grid {args.grid}; rtol {self.settings.rollout_rtol:g}, atol {self.settings.rollout_atol:g}; "
                       f"{torch.get_num_threads()} thread(s)")
        self._calls: dict[int, int] = {}

    def calls(self, case: int) -> int:
        """``n_calls`` of the simulation the rollout of ``case`` runs (the same arguments as make_rollout)."""
        if case not in self._calls:
            torch, (x0, t) = self.torch, self.cases[case]
            result = self.simulate(self.system, self.LearnedPolicy(self.approximator, self.box),
                                   torch.as_tensor(self.np.atleast_2d(x0), dtype=torch.float64), float(t[-1]),
                                   torch.as_tensor(t, dtype=torch.float64), rtol=self.settings.rollout_rtol,
                                   atol=self.settings.rollout_atol)
            self._calls[case] = result.n_calls
        return self._calls[case]

    def time(self, case: int) -> dict:
        """One timed rollout of ``case``: seconds, right-hand-side evaluations, digest of the states."""
        x0, t = self.cases[case]
        t0 = time.perf_counter()
        x = self.rollout(x0, t)
        seconds = time.perf_counter() - t0
        digest = hashlib.sha256(self.np.ascontiguousarray(x).tobytes()).hexdigest()[:16]
        return {"seconds": seconds, "calls": self.calls(case), "digest": digest}


def _summary(label: str, times: dict[int, list[dict]], batch: int) -> dict:
    """Print the medians of ``times`` (case -> timed rollouts); returns them."""
    single = [c for c in times if c >= 0]
    per_rollout = statistics.median(statistics.median(r["seconds"] for r in times[c]) for c in single)
    per_call = statistics.median(statistics.median(r["seconds"] for r in times[c]) / times[c][0]["calls"]
                                 for c in single)
    calls = statistics.median(times[c][0]["calls"] for c in single)
    print(f"{label}single start ({len(single)} starts x {len(times[single[0]])}): median "
          f"{1e3 * per_rollout:.1f} ms per rollout, {1e3 * per_call:.3f} ms per right-hand-side evaluation "
          f"(median {calls:.0f} evaluations)")
    out = {"rollout": per_rollout, "call": per_call}
    if -1 in times:
        seconds, n = statistics.median(r["seconds"] for r in times[-1]), times[-1][0]["calls"]
        print(f"{label}batch of {batch} (x {len(times[-1])}): median {1e3 * seconds:.1f} ms per rollout "
              f"({1e3 * seconds / batch:.2f} ms per start), {1e3 * seconds / n:.3f} ms per batched "
              f"right-hand-side evaluation ({n} evaluations)")
        out.update(batch=seconds, batch_call=seconds / n)
    digest = hashlib.sha256("".join(times[c][0]["digest"] for c in sorted(times)).encode()).hexdigest()[:16]
    print(f"{label}states digest {digest}")
    return out


def _serve(args: argparse.Namespace) -> None:
    bench = Rollouts(args)
    print(json.dumps({"header": bench.header}), flush=True)
    for line in sys.stdin:
        print(json.dumps(bench.time(int(line))), flush=True)


def _compare(args: argparse.Namespace) -> None:
    trees = {"after ": args.root, "before": args.compare}
    workers, times = {}, {}
    for label, root in trees.items():
        argv = [sys.executable, __file__, "--serve", "--root", str(root), "--run", str(args.run)]
        argv += [f"--{name}={getattr(args, name)}" for name in ("grid", "starts", "batch", "threads")]
        workers[label] = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        times[label] = {}
    for label, worker in workers.items():
        print(f"{label} {json.loads(worker.stdout.readline())['header']}")
    cases = list(range(args.starts)) + ([-1] if args.batch else [])
    try:
        for rep in range(args.repeats + 1):  # round 0 warms both up, untimed
            for case in cases:
                for label in (list(workers) if rep % 2 else list(workers)[::-1]):
                    workers[label].stdin.write(f"{case}\n")
                    workers[label].stdin.flush()
                    result = json.loads(workers[label].stdout.readline())
                    if rep:
                        times[label].setdefault(case, []).append(result)
    finally:
        for worker in workers.values():
            worker.stdin.close()
            worker.wait()
    medians = {label: _summary(f"{label} ", times[label], args.batch) for label in workers}
    after, before = medians["after "], medians["before"]
    print(f"before / after: {before['rollout'] / after['rollout']:.2f}x per single-start rollout"
          + (f", {before['batch'] / after['batch']:.2f}x per batch" if "batch" in after else ""))


def main() -> None:
    args = _parse()
    if args.serve:
        _serve(args)
        return
    if args.compare is not None:
        _compare(args)
        return
    bench = Rollouts(args)
    print(bench.header)
    times: dict[int, list[dict]] = {}
    for case in bench.cases:
        bench.time(case)  # warm-up
        times[case] = [bench.time(case) for _ in range(args.repeats)]
    _summary("", times, args.batch)


if __name__ == "__main__":
    main()
