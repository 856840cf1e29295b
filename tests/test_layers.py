"""The package's layers point one way: no import cycle, and the search and reading code never loads the simulator.

The import graph (:func:`import_graph`) has one node per module of ``ast_toolkit``, a package's
``__init__.py`` a node of its own (named as the package), and an edge for every ``import`` or
``from ... import`` statement anywhere in a file (top level, inside a function, under
``if TYPE_CHECKING``), relative imports resolved. The rule for an edge from module m:

* ``import a.b.c`` (with or without ``as``): m -> ``a.b.c``;
* ``from a.b import name``: m -> ``a.b`` (its ``__init__`` when it is a package, which the statement
  runs), and m -> ``a.b.name`` when that is a module (``from . import x``, ``from pkg import sub``);
* the parent packages Python initialises on the way (``a``, ``a.b`` for ``import a.b.c``) are not
  edges: a package's ``__init__`` that imports its own modules, which import their siblings, is
  the package's face, not a loop between layers; a module reaching a package through its name
  (``from ast_toolkit.policies import Policy``) is counted by the rule above;
* an edge from a package's ``__init__`` to itself (``from ast_toolkit.agents import ars`` inside
  ``agents/__init__.py``) is not a cycle and is left out.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import ast_toolkit

PACKAGE_ROOT = Path(ast_toolkit.__file__).resolve().parent


def _modules(root: Path, package: str) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__) for every .py under ``root``."""
    found = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_init = parts[-1] == "__init__"
        if is_init:
            parts = parts[:-1]
        found[".".join([package, *parts])] = (path, is_init)
    return found


def import_graph(root: Path = PACKAGE_ROOT, package: str = "ast_toolkit") -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports, by the rule of this file's docstring."""
    modules = _modules(root, package)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, (path, is_init) in modules.items():
        here = name if is_init else name.rpartition(".")[0]  # the package relative imports start from
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [source] + [f"{source}.{alias.name}" for alias in node.names]
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def test_the_graph_rule_sees_relative_function_level_and_from_package_imports(tmp_path):
    root = tmp_path / "pkg"
    _write(root, {
        "__init__.py": "",
        "a.py": "from . import b\n",                       # pkg.a -> pkg (init), pkg.b
        "b.py": "def f():\n    from .sub.c import g\n",    # inside a function
        "sub/__init__.py": "from pkg.sub import c\n",      # self edge left out
        "sub/c.py": "import pkg.a as a\nimport os\n",       # closes a -> b -> sub.c -> a
        "sub/d.py": "from ..a import x\nfrom pkg.sub import c\n",
    })
    graph = import_graph(root, "pkg")
    assert graph == {
        "pkg": set(),
        "pkg.a": {"pkg", "pkg.b"},
        "pkg.b": {"pkg.sub.c"},
        "pkg.sub": {"pkg.sub.c"},
        "pkg.sub.c": {"pkg.a"},
        "pkg.sub.d": {"pkg.a", "pkg.sub", "pkg.sub.c"},
    }
    assert cycles(graph) == [["pkg.a", "pkg.b", "pkg.sub.c"]]


def test_a_package_init_importing_its_modules_is_no_cycle_but_reaching_back_through_it_is(tmp_path):
    root = tmp_path / "pkg"
    _write(root, {
        "__init__.py": "from pkg import base, one\n",
        "base.py": "REGISTRY = {}\n",
        "one.py": "from pkg.base import REGISTRY\n",
    })
    assert cycles(import_graph(root, "pkg")) == []
    (root / "base.py").write_text("def load():\n    from pkg import one\n")  # the lazy registry fill
    assert cycles(import_graph(root, "pkg")) == [["pkg", "pkg.base", "pkg.one"]]
    (root / "base.py").write_text("REGISTRY = {}\n")
    (root / "one.py").write_text("from pkg import REGISTRY\n")  # through the package's face
    assert cycles(import_graph(root, "pkg")) == [["pkg", "pkg.one"]]


def test_the_package_import_graph_has_no_cycle():
    graph = import_graph()
    assert len(graph) > 40 and graph["ast_toolkit.sim.core"] >= {"ast_toolkit.contract", "ast_toolkit.policies"}
    assert cycles(graph) == [], "import cycles (each a set of modules that import each other)"


def test_the_contract_imports_nothing_of_the_package_and_only_the_standard_library_and_numpy():
    graph = import_graph()
    assert graph["ast_toolkit.contract"] == set()
    tree = ast.parse((PACKAGE_ROOT / "contract.py").read_text())
    roots = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    roots |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert roots - {"numpy"} <= set(sys.stdlib_module_names), roots


#: The packages (and top-level modules) of ast_toolkit, bottom layer first: each imports only from
#: layers below its own. The foundation: the contract and the file codec, the requirements, the
#: scenario, then the lane law, the policies and the run-folder format; then what is measured on an
#: episode and the trace format; the simulator; what runs on it (the evaluators, the gymnasium
#: shell, the attackers, which import no simulator); campaigns; the analysis of run folders;
#: experiments over many campaigns; the command line.
LAYERS = (
    {"(root)", "contract", "fileio", "seeds", "lanelaw"},  # (root): ast_toolkit/__init__.py, the version and the env id
    {"requirements"},
    {"scenario"},
    {"lanes", "policies", "runfolder"},
    {"measures", "traces"},
    {"sim"},
    {"evaluation", "env", "agents"},
    {"campaign"},
    {"analysis"},
    {"experiments"},
    {"cli"},
)


def _package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def test_every_package_imports_only_from_the_layers_below_it():
    graph = import_graph()
    layer = {name: i for i, names in enumerate(LAYERS) for name in names}
    packages = {_package_of(m) for m in graph}
    assert packages == set(layer), "a package of ast_toolkit missing from LAYERS, or one LAYERS names that is gone"
    upward = sorted({(_package_of(m), _package_of(t)) for m, targets in graph.items() for t in targets
                     if _package_of(m) != _package_of(t) and layer[_package_of(t)] >= layer[_package_of(m)]})
    assert upward == [], "imports at or above the importer's layer"


def test_the_lane_law_and_the_attribution_sit_beside_the_contract_and_the_scenario():
    # The lane laws are pure: the simulator runs them and the attribution re-runs them offline, so
    # neither they nor the attribution reach the simulator (or JSBSim, which only sim/ imports).
    graph = import_graph()
    assert graph["ast_toolkit.lanelaw"] == set()
    assert graph["ast_toolkit.lanes.pitch"] == {"ast_toolkit", "ast_toolkit.contract", "ast_toolkit.scenario"}
    assert graph["ast_toolkit.lanes"] <= {"ast_toolkit.lanelaw", "ast_toolkit.lanes.pitch", "ast_toolkit.lanes.fmu",
                                          "ast_toolkit.scenario"}
    # The FMU checks read the model description and load nothing: only the lane contract beside them.
    assert graph["ast_toolkit.lanes.fmu_model"] <= {"ast_toolkit.lanelaw"}
    assert graph["ast_toolkit.lanes.fmu_process"] <= {"ast_toolkit.lanes.fmu_model"}
    assert graph["ast_toolkit.lanes.fmu"] <= {"ast_toolkit.lanelaw", "ast_toolkit.lanes.fmu_model",
                                              "ast_toolkit.lanes.fmu_process"}
    replay = {"ast_toolkit.contract", "ast_toolkit.lanes", "ast_toolkit.lanelaw", "ast_toolkit.scenario",
              "ast_toolkit.measures.causes", "ast_toolkit.measures.law_attribution"}
    for name in ("attribution", "causes", "law_attribution"):
        assert graph[f"ast_toolkit.measures.{name}"] <= replay, name
    assert "ast_toolkit.lanes" in graph["ast_toolkit.sim.core"]
    assert not any(m == "ast_toolkit.sim.fcc" for m in graph)
    for path in (PACKAGE_ROOT / "lanelaw.py", PACKAGE_ROOT / "lanes" / "__init__.py", PACKAGE_ROOT / "lanes" / "pitch.py",
                 *(PACKAGE_ROOT / "measures" / f"{m}.py" for m in ("attribution", "causes", "law_attribution"))):
        tree = ast.parse(path.read_text())
        roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        roots |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert roots - {"numpy", "ast_toolkit", "pydantic"} <= set(sys.stdlib_module_names), (path.name, roots)


def test_the_policies_depend_on_the_contract_the_file_codec_and_the_seed_streams_only():
    # fileio (atomic writes, the one numpy-to-JSON codec) is a leaf like the contract: it imports
    # nothing of the package, so the policies stay at the bottom with it.
    graph = import_graph()
    assert graph["ast_toolkit.fileio"] == set() and graph["ast_toolkit.seeds"] == set()
    policies = {m for m in graph if m == "ast_toolkit.policies" or m.startswith("ast_toolkit.policies.")}
    assert policies == {"ast_toolkit.policies", *(f"ast_toolkit.policies.{m}" for m in ("attacks", "base", "battery", "branch", "event", "families", "nominal", "params"))}
    for m in sorted(policies):
        assert graph[m] <= policies | {"ast_toolkit.contract", "ast_toolkit.fileio", "ast_toolkit.seeds"}, (m, graph[m] - policies)


def _registering_modules(package_dir: Path, package: str) -> set[str]:
    """The modules of ``package_dir`` that define a class decorated ``@register`` (an attacker)."""
    found = set()
    for path in sorted(package_dir.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
            names = {d.id if isinstance(d, ast.Name) else getattr(d, "attr", None) for d in cls.decorator_list}
            if "register" in names:
                found.add(f"{package}.{path.stem}")
    return found


def _declared_kinds(package_dir: Path, package: str) -> list[tuple[str, str]]:
    """(kind, module) for every class of ``package_dir``'s modules that sets a non-empty ``kind``."""
    declared = []
    for path in sorted(package_dir.rglob("*.py")):
        module = ".".join([package, *path.relative_to(package_dir).with_suffix("").parts]).removesuffix(".__init__")
        tree = ast.parse(path.read_text(), filename=str(path))
        for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
            for stmt in cls.body:
                if isinstance(stmt, ast.Assign):
                    targets, value = [t.id for t in stmt.targets if isinstance(t, ast.Name)], stmt.value
                elif isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                    targets, value = [stmt.target.id], stmt.value
                else:
                    continue
                if targets == ["kind"] and isinstance(value, ast.Constant) and value.value:
                    declared.append((value.value, module))
    return declared


def test_the_attackers_analysis_and_trace_reader_load_neither_jsbsim_nor_the_simulator():
    code = textwrap.dedent("""
        import importlib, json, sys
        from ast_toolkit.agents import AGENTS
        attackers = sorted({cls.__module__ for cls in AGENTS.values()})
        for name in attackers + ["ast_toolkit.policies", "ast_toolkit.analysis", "ast_toolkit.analysis.report",
                                 "ast_toolkit.measures", "ast_toolkit.measures.mechanism",
                                 "ast_toolkit.measures.objectives", "ast_toolkit.measures.behaviour",
                                 "ast_toolkit.traces", "ast_toolkit.lanes", "ast_toolkit.runfolder",
                                 "ast_toolkit.measures.attribution"]:
            importlib.import_module(name)
        loaded = sorted(m for m in sys.modules
                        if m.split(".")[0] == "jsbsim" or m == "ast_toolkit.sim" or m.startswith("ast_toolkit.sim."))
        print(json.dumps({"attackers": attackers, "loaded": loaded}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=PACKAGE_ROOT.parent)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    # Every module that registers an attacker is in the registry (agents/__init__.py imports it), so
    # every attacker was checked; and the registry holds nothing else.
    assert got["attackers"] == sorted(_registering_modules(PACKAGE_ROOT / "agents", "ast_toolkit.agents"))
    assert "ast_toolkit.agents.sac" in got["attackers"]
    assert got["loaded"] == []


def test_the_policy_registry_is_full_from_the_base_module_alone_with_no_lazy_import():
    # Python runs policies/__init__.py (which imports every policy module) before policies.base.
    code = ("import json, sys; from ast_toolkit.policies.base import POLICIES; "
            "print(json.dumps({k: c.__module__ for k, c in POLICIES.items()}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=PACKAGE_ROOT.parent)
    assert out.returncode == 0, out.stderr
    # Every kind a module of the package declares is registered, by the module that declares it, once;
    # and no kind is registered that the package does not declare.
    declared = _declared_kinds(PACKAGE_ROOT / "policies", "ast_toolkit.policies")
    kinds = [k for k, _ in declared]
    assert "constant_action" in kinds and not {k for k in kinds if kinds.count(k) > 1}, kinds
    assert json.loads(out.stdout) == dict(declared)


def test_the_trace_package_imports_nothing_of_the_simulator():
    # Traces are data: the simulator reads and writes them (sim/replay.py), never the other way.
    graph = import_graph()
    traces = [m for m in graph if m == "ast_toolkit.traces" or m.startswith("ast_toolkit.traces.")]
    assert len(traces) >= 4
    reach = {m: sorted(b for b in graph[m] if b == "ast_toolkit.sim" or b.startswith("ast_toolkit.sim.")) for m in traces}
    assert all(not v for v in reach.values()), reach


def test_every_seed_salt_is_named_in_the_seed_streams_table():
    # A generator seeded from a list with a literal integer in it is a seed stream: its salt must be
    # one of ast_toolkit.seeds' names, so the reproducibility contract is in one table.
    literal = []
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        if path.name == "seeds.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and getattr(node.func, "attr", None) in ("SeedSequence", "default_rng")
                    and node.args and isinstance(node.args[0], ast.List)
                    and any(isinstance(e, ast.Constant) and isinstance(e.value, int) for e in node.args[0].elts)):
                literal.append(f"{path.relative_to(PACKAGE_ROOT)}:{node.lineno}")
    assert literal == []
