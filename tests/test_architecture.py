"""The package's imports run one way: no cycle between its modules (imports inside functions
count: a lazy import is still an arrow), and no module, script or benchmark imports another
module's private name (`_name`). docs/architecture.md draws the rooms."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


def _modules() -> dict[str, Path]:
    mods = {}
    for p in (ROOT / "mvpdata").rglob("*.py"):
        name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p
    return mods


def _imports(path: Path, name: str, mods: dict[str, Path]):
    """(target module, imported name or None) for every mvpdata import in the file."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "mvpdata":
                continue
            for a in node.names:
                sub = f"{mod}.{a.name}"
                yield (sub, None) if sub in mods else (mod, a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "mvpdata":
                    yield a.name, None


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {name: {t for t, _ in _imports(p, name, mods) if t in mods and t != name} for name, p in mods.items()}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_cycle():
    assert _cycles(_graph()) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_nothing_imports_another_modules_private_names():
    mods = _modules()
    files = [(name, p) for name, p in mods.items()]
    files += [(f"scripts.{p.stem}", p) for p in (ROOT / "scripts").rglob("*.py")]
    files += [(f"benchmarks.{p.stem}", p) for p in (ROOT / "benchmarks").rglob("*.py")]
    bad = [f"{name} imports {target}.{what}" for name, p in files for target, what in _imports(p, name, mods)
           if what and what.startswith("_") and not what.startswith("__") and target != name]
    assert bad == []


def test_contract_is_the_floor_and_click_stays_in_the_cli():
    mods = _modules()
    assert [t for t, _ in _imports(mods["mvpdata.contract"], "mvpdata.contract", mods)] == []
    for name, p in mods.items():
        tree = ast.parse(p.read_text())
        uses_click = any(isinstance(n, (ast.Import, ast.ImportFrom)) and
                         any((getattr(n, "module", None) or a.name).split(".")[0] == "click" for a in n.names)
                         for n in ast.walk(tree))
        assert not uses_click or name == "mvpdata.cli" or name.startswith("mvpdata.cli."), name


#: (the room, the rooms it may not import, why): each rule of docs/architecture.md's table that
#: runs against the flow, checked on the import graph (lazy imports count)
ROOM_RULES = [
    ("mvpdata.sim", ("mvpdata.models", "mvpdata.train", "mvpdata.stages", "mvpdata.policies"),
     "the simulator knows no model, trainer or stage"),
    ("mvpdata.models", ("mvpdata.train", "mvpdata.stages"), "networks know no trainer or stage"),
    ("mvpdata.policies", ("mvpdata.train", "mvpdata.stages"), "the policy knows no trainer or stage"),
    ("mvpdata.analyze", ("mvpdata.stages",), "analyses read outputs, never a stage's internals"),
    ("mvpdata.stages.eval", ("mvpdata.train",), "eval meets a policy through policies/, not the trainer"),
    ("mvpdata.train", ("mvpdata.analyze", "mvpdata.stages", "mvpdata.site", "mvpdata.experiments"),
     "training takes its pictures and parts from the rooms below it"),
    ("mvpdata.site", ("mvpdata.stages", "mvpdata.train", "mvpdata.sim", "mvpdata.cli"),
     "browse shows what the stages wrote; it runs nothing"),
    ("mvpdata.core", ("mvpdata.configs", "mvpdata.ops", "mvpdata.sources", "mvpdata.store", "mvpdata.sim",
                      "mvpdata.models", "mvpdata.policies", "mvpdata.train", "mvpdata.stages", "mvpdata.experiments",
                      "mvpdata.analyze", "mvpdata.site", "mvpdata.cli"),
     "infrastructure stands on the contract alone"),
    ("mvpdata.ops", ("mvpdata.core", "mvpdata.store", "mvpdata.stages", "mvpdata.cli", "mvpdata.experiments"),
     "the maths holds no files, processes or command line"),
]


def _in(name: str, room: str) -> bool:
    return name == room or name.startswith(room + ".")


def _violations(graph: dict[str, set[str]]) -> list[str]:
    """Every import in graph that a room rule, or the stage rule (no stage imports another: what
    two stages share lives a floor down), forbids."""
    bad = []
    for name, targets in sorted(graph.items()):
        for room, forbidden, why in ROOM_RULES:
            if _in(name, room):
                bad += [f"{name} imports {t}: {why}" for t in sorted(targets) if any(_in(t, f) for f in forbidden)]
        if _in(name, "mvpdata.stages") and name != "mvpdata.stages":
            bad += [f"{name} imports {t}: a stage never imports another" for t in sorted(targets)
                    if _in(t, "mvpdata.stages") and t not in (name, "mvpdata.stages")]
    return bad


def test_every_room_imports_only_what_its_rules_allow():
    assert _violations(_graph()) == []


@pytest.mark.parametrize("planted", [
    ("mvpdata.stages.merge", "mvpdata.stages.render_views"),
    ("mvpdata.core.manifest", "mvpdata.store.common"),
    ("mvpdata.train.mae", "mvpdata.analyze.preview"),
    ("mvpdata.ops.render", "mvpdata.core.parallel"),
    ("mvpdata.sim.episode", "mvpdata.policies.rvt.actor"),
])
def test_the_room_rules_find_a_planted_import(planted):
    # a test of the test: the real graph with one forbidden arrow added fails, naming it
    g = {k: set(v) for k, v in _graph().items()}
    g[planted[0]].add(planted[1])
    bad = _violations(g)
    assert len(bad) == 1 and bad[0].startswith(f"{planted[0]} imports {planted[1]}"), bad


def test_the_maths_holds_no_files_processes_or_command_line():
    """ops/ is arrays in, arrays out: it imports no infrastructure room, store, zarr or process pool."""
    for name, p in _modules().items():  # its rooms: ROOM_RULES
        if name.startswith("mvpdata.ops"):
            assert _forbidden_in_maths(p.read_text()) == [], name


def _forbidden_in_maths(source: str) -> list[str]:
    """The imports of a module that ops/ may not make: zarr, click, json, multiprocessing, or a
    process pool (concurrent.futures' ProcessPoolExecutor; its thread pool is allowed: the
    renderer's threads share the arrays they draw into)."""
    bad = []
    for n in ast.walk(ast.parse(source)):
        if isinstance(n, ast.Import):
            pairs = [(a.name, None) for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            pairs = [(n.module or "", a.name) for a in n.names]
        else:
            continue
        for module, what in pairs:
            if module.split(".")[0] in {"zarr", "multiprocessing", "click", "json"} \
                    or module.startswith("concurrent.futures.process") or what == "ProcessPoolExecutor":
                bad.append(f"{module}.{what}" if what else module)
    return bad


def test_the_maths_rule_finds_a_process_pool():
    assert _forbidden_in_maths("from concurrent.futures import ThreadPoolExecutor\nimport numpy") == []
    assert _forbidden_in_maths("from concurrent.futures import ProcessPoolExecutor") == [
        "concurrent.futures.ProcessPoolExecutor"]
    assert _forbidden_in_maths("import multiprocessing.pool\nimport json") == ["multiprocessing.pool", "json"]


def test_the_settings_import_only_the_contract():
    """configs/ is read by the command line to build its options: nothing heavier than the
    contract (no torch, no trainer, no model)."""
    g = _graph()
    for name in g:
        if name.startswith("mvpdata.configs"):
            allowed = {"mvpdata.contract"} | {n for n in g if n.startswith("mvpdata.configs")}
            assert g[name] <= allowed, (name, g[name] - allowed)


def test_the_package_root_shows_the_layers():
    """At most 8 modules beside the subpackages at the package root: the rest live in their rooms."""
    root = sorted(p.name for p in (ROOT / "mvpdata").glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert len(root) <= 8, root


#: a module past this many lines holds two roles; a function past MAX_FUNCTION_LINES, several steps
#: a reader cannot hold at once (docstring included): each is split by what its parts do
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 500, 100


def _too_long(files: dict[str, str]) -> list[str]:
    """The modules (name -> source) over MAX_MODULE_LINES lines and the functions over
    MAX_FUNCTION_LINES, each with its length."""
    bad = []
    for name, text in sorted(files.items()):
        if text.count("\n") > MAX_MODULE_LINES:
            bad.append(f"{name}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    bad.append(f"{name}.{node.name}: {n} lines")
    return bad


def test_no_module_or_function_outgrows_one_role():
    assert _too_long({name: p.read_text() for name, p in _modules().items()}) == []


def test_the_size_rule_finds_a_long_module_and_a_long_function():
    # a test of the test: a module one line over, and a function one line over, are both named
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    long_fn = f"def f():\n{body}\n    return x0\n"
    assert _too_long({"m": long_fn}) == ["m.f: 101 lines"]
    assert _too_long({"m": "x = 1\n" * (MAX_MODULE_LINES + 1)}) == [f"m: {MAX_MODULE_LINES + 1} lines"]
    assert _too_long({"m": "x = 1\n" * MAX_MODULE_LINES}) == []


def test_every_name_is_imported_from_the_module_that_defines_it():
    """No re-export shims: a name imported from a module (package __init__ aside) is defined
    there, so each name has one home, and moving it breaks its users loudly."""
    mods = _modules()
    inits = {name for name, p in mods.items() if p.name == "__init__.py"}

    @functools.cache
    def defines(mod: str) -> set[str]:
        out = set()
        for node in ast.parse(mods[mod].read_text()).body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                out.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                for tgt in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    out |= {n.id for n in ast.walk(tgt) if isinstance(n, ast.Name)}
        return out

    files = list(mods.items())
    files += [(f"tests.{p.stem}", p) for p in (ROOT / "tests").rglob("*.py")]
    files += [(f"scripts.{p.stem}", p) for p in (ROOT / "scripts").rglob("*.py")]
    files += [(f"benchmarks.{p.stem}", p) for p in (ROOT / "benchmarks").rglob("*.py")]
    bad = [f"{name} imports {what} from {target}" for name, p in files for target, what in _imports(p, name, mods)
           if what and target in mods and target not in inits and what not in defines(target)]
    assert bad == []


def test_the_tests_mirror_the_package():
    """tests/<room>/test_*.py, one folder per room of the package (the architecture test and the
    shared helpers at the top)."""
    rooms = {p.name for p in (ROOT / "mvpdata").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    for p in (ROOT / "tests").rglob("test_*.py"):
        rel = p.relative_to(ROOT / "tests")
        assert len(rel.parts) == 2 and rel.parts[0] in rooms or rel == Path("test_architecture.py"), rel


def test_the_stages_keep_no_state_between_calls():
    """No stage module holds mutable state at module level (a dict, list or set bound to a name
    that is not a CONSTANT), nor rebinds a global: what a call computes comes from its arguments."""
    for p in (ROOT / "mvpdata" / "stages").glob("*.py"):
        tree = ast.parse(p.read_text())
        assert not any(isinstance(n, ast.Global) for n in ast.walk(tree)), p.name
        for node in tree.body:
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and isinstance(node.value, (ast.Dict, ast.List, ast.Set,
                                                                                          ast.Call)):
                names = [t.id for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
                         if isinstance(t, ast.Name)]
                assert all(n.isupper() and not n.startswith("_") for n in names), (p.name, names)


def test_every_writer_of_a_manifest_decides_through_prepare_output():
    """Every module that starts a stage's manifest (new_manifest) also calls prepare_output (or
    hands it to on_main): it is what finds an output up to date, and what a pipeline's look at an
    equal output under another name (core.outputs.only_if_finished) relies on to write nothing
    into it."""
    writers = []
    for p in (ROOT / "mvpdata").rglob("*.py"):
        tree = ast.parse(p.read_text())
        called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        if "new_manifest" in called and p.name != "manifest.py":
            writers.append(p.name)
            assert "prepare_output" in used, p
    assert len(writers) >= 10, writers  # the builds, views, demos, import, merge, eval, exports, training, browse
