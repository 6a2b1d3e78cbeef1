"""Fault-injection probe of run directories and test-set stores (issue 14; docs/fault_injection.md).

    PYTHONPATH=. python scripts/fault_probe.py [--json out.json]

Tries every case of the table in docs/fault_injection.md on a tiny double-integrator run and
test set and classifies each outcome:

- ``clear error``: a typed torchtraj error whose message names the file or setting, raised
  before anything on disk changed (for refused settings) and without running stored code;
- ``handled``: no error, and the result equals an undisturbed one (a repaired entry, a kill
  resumed to identical data, a flipped byte that does not matter);
- ``silent failure``: no error but a different result, an untyped error, or stored code ran;
- ``data lost``: data stored before the fault is gone after recovery.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import torch

import torchtraj
import torchtraj.io
from approximators import Approximator, ExactGP
from torchtraj.errors import TorchTrajError
from torchtraj.learning import HermiteSimpson, LearningLoop, StrategySimulation
from torchtraj.ocp.store import MANIFEST, TrajectoryStore
from torchtraj.ocp.testsets import generate_testset
from torchtraj.problem import PointToPointProblem
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator, ManutecR3

X = torch.tensor([[0.3, -0.2], [1.0, 0.5], [-2.0, 0.1]], dtype=torch.float64)
TESTSET = dict(name="distance_groups", n_per_group=1, seed=5, system="double_integrator", method="trapezoidal",
               intervals=8, executor="serial", progress=False)
TIMINGS = ("solve_time", "fit_time", "strategy_time", "bookkeeping_time")
results: list[tuple[str, str, str]] = []


def record(group: str, case: str, outcome: str) -> None:
    results.append((group, case, outcome))
    print(f"{outcome:15s} {group}: {case}", flush=True)


def expect_error(group: str, case: str, fn, names: str, unchanged: Path | None = None) -> None:
    before = snapshot(unchanged) if unchanged is not None else None
    try:
        fn()
    except TorchTrajError as exc:
        changed = unchanged is not None and snapshot(unchanged) != before
        record(group, case, "silent failure" if changed or names not in str(exc) else "clear error")
        return
    except Exception as exc:  # noqa: BLE001 - an untyped error is a failure of the probe's target
        record(group, case, f"silent failure ({type(exc).__name__})")
        return
    record(group, case, "silent failure")


def snapshot(root: Path) -> dict:
    if not root.exists():
        return {}
    return {p.relative_to(root).as_posix(): p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


def seed() -> None:
    torch.manual_seed(0), np.random.seed(0), random.seed(0)


def loop(run_dir: Path, budget: int = 2, **kw) -> LearningLoop:
    seed()
    kw = {"progress": False, "logger": "none", **kw}
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=30, warm_max_iter=10), [HaltonStrategy(mu=0.3)],
                        run_dir, solver=HermiteSimpson(intervals=12), budget=budget, **kw)


def fit(run_dir: Path, **kw):
    return loop(run_dir, **kw).run()  # writes run.json too


def run_data(run_dir: Path) -> dict:
    store = TrajectoryStore(run_dir / "trajectories")
    entries = json.loads((run_dir / "trajectories" / MANIFEST).read_text())["entries"]
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    return {"keys": store.keys(), "x": [store.read(k).x.tolist() for k in store.keys()],
            "meta": {k: e["meta"] for k, e in entries.items()},
            "records": [{k: v for k, v in r.items() if k not in TIMINGS} for r in state["records"]],
            "u": Approximator.load(run_dir / "approximator.pt").predict_mean(X).tolist()}


def flip(path: Path, rng_seed: int, n: int = 8) -> None:
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(rng_seed)
    start = int(rng.integers(0, len(data) - n))
    data[start:start + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


class Killed(BaseException):
    pass


REAL_COMMIT = torchtraj.io._commit


class Writes:
    def __init__(self, kill_at=None):
        self.kill_at, self.count, self.real = kill_at, 0, REAL_COMMIT

    def __call__(self, tmp, path):
        self.count += 1
        if self.count == self.kill_at:
            shutil.copy(tmp, f"{tmp}.killed.tmp")
            raise Killed()
        self.real(tmp, path)


def _touch(path):
    Path(path).write_text("ran")


class Forged:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return _touch, (self.marker,)


def copy_of(reference: Path, tmp: Path, name: str) -> Path:
    dst = tmp / name
    shutil.copytree(reference, dst)
    return dst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="fault_probe_"))
    reference = tmp / "reference"
    fit(reference)
    want = run_data(reference)

    # --- code execution from a run directory ------------------------------------------------------
    marker = tmp / "marker"
    run = copy_of(reference, tmp, "forged_ckpt")
    torch.save({"fingerprint": "x", "payload": Forged(marker)}, run / "checkpoint.pt")
    expect_error("code execution", "forged checkpoint.pt pickle", lambda: loop(run).run(), "checkpoint.pt")
    forged = {**torch.load(reference / "approximator.pt", weights_only=True), "version": 1, "model": Forged(marker)}
    torch.save(forged, tmp / "forged_approx.pt")
    expect_error("code execution", "forged approximator.pt pickle", lambda: Approximator.load(tmp / "forged_approx.pt"),
                 "forged_approx.pt")
    if marker.exists():
        record("code execution", "stored code ran", "silent failure")
    for where in ("class_path", "data_filter"):
        state = {**torch.load(reference / "approximator.pt", weights_only=True), "version": 1}
        state.pop("sha256")
        if where == "class_path":
            state["class_path"] = "this.Nope"
        else:
            state["config"] = {**state["config"], "data_filter": {"class_path": "this.Nope", "init_args": {}}}
        torch.save(state, tmp / f"nope_{where}.pt")
        script = (f"import sys\nfrom approximators import Approximator\ntry:\n    Approximator.load("
                  f"{str(tmp / f'nope_{where}.pt')!r})\nexcept Exception as e:\n    print(type(e).__name__)\n"
                  "print('imported' if 'this' in sys.modules else 'clean')\n")
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=os.environ).stdout
        ok = "StoreError" in out and "clean" in out and "Beautiful" not in out
        record("code execution", f"stored {where} 'this.Nope'", "clear error" if ok else "silent failure")

    run = copy_of(reference, tmp, "forged_system")
    info = json.loads((run / "run.json").read_text())
    (run / "run.json").write_bytes(torchtraj.io.json_with_digest({**info, "system": {"class_path": "this.Nope",
                                                                                     "init_args": {}}}))
    script = (f"import sys, torchtraj\ntry:\n    torchtraj.load_policy({str(run)!r})\nexcept Exception as e:\n"
              "    print(type(e).__name__)\nprint('imported' if 'this' in sys.modules else 'clean')\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=os.environ).stdout
    ok = "StoreError" in out and "clean" in out and "Beautiful" not in out
    record("code execution", "run.json system 'this.Nope' (valid checksum)", "clear error" if ok else "silent failure")

    # --- corruption -------------------------------------------------------------------------------
    for s in range(30):
        path = tmp / f"flip_{s}.pt"
        shutil.copy(reference / "approximator.pt", path)
        flip(path, s)
        try:
            same = Approximator.load(path).predict_mean(X).tolist() == want["u"]
            record("corruption", f"8-byte flip {s} in approximator.pt", "handled" if same else "silent failure")
        except TorchTrajError as exc:
            record("corruption", f"8-byte flip {s} in approximator.pt",
                   "clear error" if path.name in str(exc) else "silent failure")
    for name, n_cases in (("checkpoint.pt", 10), ("trajectories/attempt_0001.npz", 10)):
        for s in range(n_cases):
            run = copy_of(reference, tmp, f"flip_{Path(name).stem}_{s}")
            flip(run / name, s)
            try:
                loop(run).run()
                record("corruption", f"8-byte flip {s} in {name}, resume",
                       "handled" if run_data(run) == want else "silent failure")
            except TorchTrajError as exc:
                record("corruption", f"8-byte flip {s} in {name}, resume",
                       "clear error" if Path(name).name in str(exc) else "silent failure")
    info = json.loads((reference / "run.json").read_text())
    pendulum = {"class_path": "torchtraj.systems.Pendulum", "init_args": {}}
    for case, text in (("run.json names another system", json.dumps({**info, "system": pendulum})),
                       ("run.json truncated", json.dumps(info)[:40]), ("run.json is {}", "{}")):
        run = copy_of(reference, tmp, "runjson_" + str(abs(hash(case))))
        (run / "run.json").write_text(text)
        expect_error("corruption", case, lambda run=run: torchtraj.load_policy(run), "run.json")
    for case, name in (("manifest.json deleted", "trajectories/manifest.json"),
                       ("trajectory file deleted", "trajectories/attempt_0001.npz"),
                       ("approximators/attempt_0000.pt deleted", "approximators/attempt_0000.pt"),
                       ("checkpoint.pt deleted", "checkpoint.pt")):
        run = copy_of(reference, tmp, "deleted_" + Path(name).stem)
        (run / name).unlink()
        expect_error("corruption", f"{case}, resume", lambda run=run: loop(run).run(), Path(name).name)
    run = copy_of(reference, tmp, "deleted_latest")
    (run / "approximator.pt").unlink()
    loop(run).run()
    record("corruption", "approximator.pt deleted, resume", "handled" if run_data(run) == want else "data lost")
    run = copy_of(reference, tmp, "lost_entry")
    manifest = json.loads((run / "trajectories" / MANIFEST).read_text())
    manifest["entries"].pop("attempt_0001")
    (run / "trajectories" / MANIFEST).write_text(json.dumps(manifest))
    loop(run).run()
    record("corruption", "trajectory file without its manifest entry, resume",
           "handled" if run_data(run) == want else "data lost")

    # --- kills at every write point ---------------------------------------------------------------
    counter = Writes()
    torchtraj.io._commit = counter
    fit(tmp / "count")
    n_fit = counter.count
    for k in range(1, n_fit + 1):
        run = tmp / f"kill_fit_{k}"
        torchtraj.io._commit = Writes(kill_at=k)
        try:
            fit(run)
        except Killed:
            pass
        torchtraj.io._commit = Writes()
        fit(run)
        stray = list(run.rglob("*.tmp"))
        record("kill", f"fit killed at write {k}/{n_fit}", "handled" if run_data(run) == want and not stray
               else "data lost")
    counter = Writes()
    torchtraj.io._commit = counter
    generate_testset(out=tmp / "set_ref", **TESTSET)
    ref_set = TrajectoryStore(tmp / "set_ref")
    ref_meta = {k: ref_set.meta(k) for k in ref_set.keys()}
    n_set = counter.count
    for k in range(1, n_set + 1):
        out = tmp / f"kill_set_{k}"
        torchtraj.io._commit = Writes(kill_at=k)
        try:
            generate_testset(out=out, **TESTSET)
        except Killed:
            pass
        torchtraj.io._commit = Writes()
        store = generate_testset(out=out, **TESTSET)
        same = {key: store.meta(key) for key in store.keys()} == ref_meta and all(
            np.array_equal(store.read(key).x, ref_set.read(key).x) for key in ref_set.keys())
        record("kill", f"testset killed at write {k}/{n_set}",
               "handled" if same and not list(out.glob("*.tmp")) else "data lost")
    torchtraj.io._commit = REAL_COMMIT

    # --- bad settings, refused before anything is written --------------------------------------------
    base = DoubleIntegrator().point_to_point()
    new = tmp / "never_created"
    for case, fn, names in (
        ("budget -1", lambda: loop(new, budget=-1), "budget"),
        ("budget 0", lambda: loop(new, budget=0), "budget"),
        ("max_failures -3", lambda: loop(new, max_failures=-3), "max_failures"),
        ("points_per_trajectory 1", lambda: loop(new, points_per_trajectory=1), "points_per_trajectory"),
        ("x_start NaN", lambda: loop(new, problem=base.replace(x_start=[np.nan, 0.0])), "x_start"),
        ("x_start outside the box", lambda: loop(new, problem=base.replace(x_start=[7.0, 0.0])), "x_start"),
        ("x_goal outside the box", lambda: loop(new, problem=base.replace(x_goal=[9.0, 0.0])), "x_goal"),
        ("logger 'bogus'", lambda: loop(new, logger="bogus"), "logger"),
        ("simulation rtol -1", lambda: loop(new, simulation=StrategySimulation(rollout_rtol=-1.0)), "rollout_rtol"),
        ("3-D state box for the 6-D robot", lambda: PointToPointProblem.from_dict(
            {"state_box": {"lower": [-1.0] * 3, "upper": [1.0] * 3}}, base=ManutecR3().point_to_point()),
         "state_box"),
        ("testset n_per_group -2", lambda: generate_testset(out=new, **{**TESTSET, "n_per_group": -2}),
         "n_per_group"),
        ("testset seed -1", lambda: generate_testset(out=new, **{**TESTSET, "seed": -1}), "seed"),
        ("testset intervals 0", lambda: generate_testset(out=new, **{**TESTSET, "intervals": 0}), "intervals"),
    ):
        expect_error("bad settings", case, fn, names, unchanged=new)
    run = copy_of(reference, tmp, "refused")
    expect_error("bad settings", "resume with other settings (points)",
                 lambda: loop(run, points_per_trajectory=30).run(), "other settings", unchanged=run)
    expect_error("bad settings", "resume with budget -1", lambda: loop(run, budget=-1).run(), "budget", unchanged=run)
    zero = base.replace(x_start=[4.9, 3.0])
    expect_error("bad settings", "run without a successful trajectory",
                 lambda: loop(tmp / "zero", budget=1, max_failures=0, problem=zero).run(), "no successful")

    # --- a second process on the same directory ------------------------------------------------------
    run = copy_of(reference, tmp, "locked")
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom torchtraj.dirlock import DirectoryLock\n"
                               "lock = DirectoryLock(sys.argv[1]).acquire()\nprint('locked', flush=True)\n"
                               "time.sleep(600)\n", str(run)], stdout=subprocess.PIPE, text=True, env=os.environ)
    holder.stdout.readline()
    expect_error("lock", "second process on a run directory", lambda: loop(run).run(), f"pid {holder.pid}",
                 unchanged=run)
    holder.kill()
    holder.wait()

    counts = Counter(outcome.split(" (")[0] for _, _, outcome in results)
    figures = {"cases tried": len(results), "clear errors": counts["clear error"], "handled": counts["handled"],
               "silent failures": counts["silent failure"], "data lost": counts["data lost"]}
    print(json.dumps(figures, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"figures": figures, "cases": results}, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
