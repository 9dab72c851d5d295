"""The package's imports run one way: no cycle between its modules (imports inside functions
count: a lazy import is still an arrow), and no module, script or benchmark imports another
module's private name (`_name`). docs/architecture.md draws the rooms."""

from __future__ import annotations

import ast
from pathlib import Path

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


def test_the_simulator_knows_no_model_and_eval_no_trainer():
    g = _graph()

    def reaches(name: str) -> set[str]:
        return set(g[name])

    for name in g:
        if name.startswith("mvpdata.sim"):
            bad = {d for d in reaches(name) if d.startswith(("mvpdata.models", "mvpdata.train", "mvpdata.stages"))
                   or d == "mvpdata.policy"}
            assert not bad, (name, bad)
        if name.startswith("mvpdata.models"):
            assert not {d for d in reaches(name) if d.startswith("mvpdata.train")}, name
    assert not {d for d in reaches("mvpdata.stages.eval") if d.startswith("mvpdata.train")}
