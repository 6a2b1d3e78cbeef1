"""The package layering: every import of the packages, function-local ones included, goes down the
layer table below (or to a same-layer unit it lists), and the imports form no cycle.

A *unit* is a sub-package of torchtraj (``torchtraj.learning``), a top-level module of torchtraj
(``torchtraj.export``), the package root (``torchtraj``) or the ``approximators`` package.  A
unit may import the units of lower layers and itself; a unit of its own layer only where
:data:`SAME_LAYER` lists the pair (``utilities`` are leaves of each other: any edge among them,
acyclic).  There is no exception list: an upward edge is a failure.
"""

from __future__ import annotations

import ast

import pytest

from tests.test_package_hygiene import package_modules

#: the layers from the bottom up: unit -> why it sits there
LAYERS: list[tuple[str, dict[str, str]]] = [
    ("utilities", {
        "errors": "the typed errors everything raises",
        "version": "the version string",
        "io": "atomic writes, checksums, checked torch files",
        "validation": "input checks, jsonable, class paths checked before import",
        "strict_yaml": "YAML without duplicate keys",
        "configfiles": "the shipped configs and the files a config names",
        "box": "boxes (bounds) of states and controls",
        "problem": "the point-to-point OCP as plain data; systems build their default problem from it",
        "threads": "pinned torch / BLAS thread counts",
        "dirlock": "one writer per directory",
        "runtime": "process-wide thread settings, parent-death handling of workers",
        "parallel": "executors for any picklable task (OCP solves, a study's cells); knows no task",
        "exported": "the torch-only loader of an export file: imports nothing of torchtraj (checked below)",
    }),
    ("domain", {
        "systems": "control systems (dynamics in torch and CasADi), kinematics, perturbed plants",
        "simulation": "closed-loop simulation, policies, the LQR-PI hand-over",
        "ocp": "transcriptions, collocation, trajectories, the trajectory store, test sets",
        "approximators": "the approximator interface and backends (imports torchtraj's utilities only)",
        "provenance": "the source commit and library versions a record carries",
    }),
    ("strategies and export", {
        "strategies": "start-state strategies and their contract suite",
        "controller": "the library side of the exported Controller (hand-over record)",
        "export_fused": "the RBF GP's law in seven operations",
        "export": "a policy as a torch-only artefact (takes the policy's parts, not the policy module)",
        "export_check": "an exported law's closed loop against the library's",
    }),
    ("run", {
        "run": "a run directory and every file in it (run.json, checkpoint, approximators, log); learning writes "
               "it, policy / evaluation / study read it, so it sits below all of them",
    }),
    ("stages", {
        "learning": "the loop of Fig. 1, its settings, its callback interface (knows no evaluation, no policy)",
        "policy": "load_policy / TrainedPolicy from a run (knows no learning)",
    }),
    ("evaluation", {
        "evaluation": "closed-loop evaluation, metrics, figures, the validation callback learning is handed",
    }),
    ("experiment", {
        "experiment": "the composition root: fit (with its callbacks), make_testset, evaluate_run, export_run",
    }),
    ("study", {
        "study": "grids of experiments (sweep.py calls the composition root per cell), their tables and figures",
    }),
    ("command line", {
        "cli": "the torchtraj command (LightningCLI) over experiment and study",
    }),
    ("entry points", {
        "console": "the console script: thread settings, then the CLI",
        "__main__": "python -m torchtraj",
        "torchtraj": "the package root: load_policy and PointToPointProblem, imported lazily",
    }),
]

#: units whose imports of each other are free (acyclic: the cycle test)
FREE_WITHIN = {"utilities"}

#: allowed edges between two units of one layer (importer, imported) -> why
SAME_LAYER: dict[tuple[str, str], str] = {
    ("ocp", "systems"): "a transcription is built from a system's dynamics",
    ("simulation", "systems"): "a simulation integrates a system's dynamics",
    ("provenance", "ocp"): "the library versions the trajectory store records",
    ("export", "controller"): "the hand-over record an export carries",
    ("export", "export_fused"): "the fused law is an option of the export",
    ("__main__", "console"): "python -m torchtraj runs the console script",
}

#: units that import nothing of the project at all
STANDALONE = {"exported"}

LAYER_OF = {unit: (i, name) for i, (name, units) in enumerate(LAYERS) for unit in units}


def unit_of(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "torchtraj":
        return parts[0]
    return parts[1] if len(parts) > 1 else "torchtraj"


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports anywhere in its body (module level and inside
    functions).  ``from a.b import c`` is an edge to where ``a.b``'s attribute ``c`` comes from: the
    module ``a/b/__init__.py`` re-exports it from, else the module ``a.b.c``, else ``a.b``."""
    modules = package_modules()
    trees = {name: ast.parse(path.read_text(), str(path)) for name, path in modules.items()}

    def imports(name: str):
        """(node, absolute base) of every ``from ... import`` and (node, None) of every ``import``."""
        is_package = modules[name].name == "__init__.py"
        for node in ast.walk(trees[name]):
            if isinstance(node, ast.Import):
                yield node, None
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                yield node, base

    def owner(target: str) -> str:
        while target and target not in modules:  # `import a.b.c` where c is an attribute
            target = target.rpartition(".")[0]
        return target

    reexports: dict[str, dict[str, str]] = {}  # package -> attribute -> the module it comes from
    for name, path in modules.items():
        if path.name == "__init__.py":
            for node, base in imports(name):
                if base is not None and owner(base) and owner(base) != name:
                    for alias in node.names:
                        reexports.setdefault(name, {})[alias.asname or alias.name] = owner(base)
    graph: dict[str, set[str]] = {}
    for name in modules:
        edges = graph.setdefault(name, set())
        for node, base in imports(name):
            if base is None:
                targets = [alias.name for alias in node.names]
            else:
                targets = [reexports.get(base, {}).get(alias.name)
                           or (f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
                           for alias in node.names]
            for target in map(owner, targets):
                if target and target != name:
                    edges.add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Every edge the layer table does not allow, as ``importer -> imported (why)``."""
    out = []
    for module, targets in sorted(graph.items()):
        a = unit_of(module)
        for target in sorted(targets):
            b = unit_of(target)
            if a == b:
                continue
            (la, name_a), (lb, name_b) = LAYER_OF[a], LAYER_OF[b]
            if a in STANDALONE:
                out.append(f"{module} -> {target} ({a} imports nothing of the project)")
            elif lb > la:
                out.append(f"{module} -> {target} (upward: {name_a} imports {name_b})")
            elif lb == la and name_a not in FREE_WITHIN and (a, b) not in SAME_LAYER:
                out.append(f"{module} -> {target} (within {name_a}: {a} -> {b} is not in SAME_LAYER)")
    return out


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_every_unit_has_a_layer(graph):
    units = {unit_of(m) for m in graph}
    assert sorted(units - set(LAYER_OF)) == [], "place the new unit in LAYERS (with why)"
    assert sorted(set(LAYER_OF) - units) == [], "a unit of LAYERS no longer exists"
    assert all(a in LAYER_OF and b in LAYER_OF and LAYER_OF[a] == LAYER_OF[b] for a, b in SAME_LAYER)


def test_the_imports_go_down_the_layers(graph):
    assert violations(graph) == []


def test_the_layering_check_finds_an_upward_or_sideways_edge():
    assert violations({"torchtraj.learning.loop": {"torchtraj.evaluation.evaluate"}}) == [
        "torchtraj.learning.loop -> torchtraj.evaluation.evaluate (upward: stages imports evaluation)"]
    assert violations({"torchtraj.policy": {"torchtraj.learning.loop"}}) == [
        "torchtraj.policy -> torchtraj.learning.loop (within stages: policy -> learning is not in SAME_LAYER)"]
    assert violations({"torchtraj.exported": {"torchtraj.errors"}}) != []
    assert violations({"torchtraj.experiment": {"torchtraj.learning.loop", "torchtraj.run.info"},
                       "torchtraj.io": {"torchtraj.errors"}}) == []


def test_the_import_graph_sees_function_local_imports_and_reexports(graph):
    assert "torchtraj.policy" in graph["torchtraj"]  # load_policy imports it inside the function
    assert "torchtraj.evaluation.progress" in graph["torchtraj.experiment"]  # inside fit
    # `from torchtraj.evaluation import evaluate` is run.py's function, not the module evaluate.py
    assert "torchtraj.evaluation.run" in graph["torchtraj.experiment"]


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_packages_have_no_import_cycle(graph):
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)
