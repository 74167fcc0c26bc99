"""The layer rule of the README, read from the code: a package imports only from its own layer
or the layers below, and the rig's runtime (pentabot.host) never imports the simulator, the
firmware tooling or the software-in-the-loop package.

Every import is parsed with ast, function-level and TYPE_CHECKING imports included.
`python tests/test_layers.py` prints which package imports which (the README's diagram).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pentabot"

# The README's layers; a module belongs to the longest prefix listed here.
LAYERS: dict[str, int] = {
    "pentabot": 0,  # the package root: version and the lazy gymnasium registration
    "pentabot.protocol": 0,
    "pentabot.model": 0,
    "pentabot.policies": 0,
    "pentabot.errors": 0,
    "pentabot.config": 0,
    "pentabot.source_tree": 0,
    "pentabot.extras": 0,
    "pentabot.cli_args": 0,  # the command-line validators every command (and bench) uses
    "pentabot.sim": 1,
    "pentabot.firmware": 1,
    "pentabot.host": 2,
    "pentabot.training": 2,
    "pentabot.ident": 2,  # system identification: the host's log reader, the model and the simulator
    "pentabot.sil": 3,
    "pentabot.bench": 3,
    "pentabot.daemon": 3,
    "pentabot.sweep": 3,  # sweeps on Ray: trains through pentabot.training, benches through sim and bench robust
    "pentabot.daemon.rig": 3,       # listed on their own for FORBIDDEN below
    "pentabot.daemon.service": 3,
    "pentabot.daemon.api": 3,
    "pentabot.cli": 4,
    "pentabot.commands": 4,
}
# Imports that the layer numbers allow but the architecture does not.
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "pentabot.host": ("pentabot.sim", "pentabot.firmware", "pentabot.sil"),  # the rig runs without them
    # the daemon's rig-facing modules; only sim_rig (--camera sim) and client (tests) may reach further
    "pentabot.daemon.rig": ("pentabot.sim", "pentabot.firmware", "pentabot.sil"),
    "pentabot.daemon.service": ("pentabot.sim", "pentabot.firmware", "pentabot.sil"),
    "pentabot.daemon.api": ("pentabot.sim", "pentabot.firmware", "pentabot.sil"),
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def owner(module: str) -> str | None:
    """The LAYERS key `module` belongs to (longest prefix), or None for a module outside pentabot."""
    if module == "pentabot":
        return module  # the root package alone: a new module under it must be placed in LAYERS
    best = None
    for key in LAYERS:
        if key != "pentabot" and (module == key or module.startswith(key + ".")) and (
            best is None or len(key) > len(best)
        ):
            best = key
    return best


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every pentabot import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # `from pentabot import sim` imports the package pentabot.sim
            found += [(node.lineno, f"{target}.{alias.name}") for alias in node.names]
    return [(line, mod) for line, mod in found if mod == "pentabot" or mod.startswith("pentabot.")]


def resolve(module: str) -> str | None:
    """The owning package of an imported name (`pentabot.model.scenario.load_scenario` -> pentabot.model)."""
    parts = module.split(".")
    while parts:
        candidate = ".".join(parts)
        if (ROOT / Path(*parts)).with_suffix(".py").is_file() or (ROOT / Path(*parts) / "__init__.py").is_file():
            return owner(candidate)
        parts.pop()
    return None


def violations() -> list[str]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        src = owner(module_name(path))
        rel = path.relative_to(ROOT)
        if src is None:
            out.append(f"{rel}: module {module_name(path)} is in no layer: add its package to LAYERS and the README")
            continue
        for line, mod in imports(path):
            dst = resolve(mod)
            if dst is None or dst == src:
                continue
            if LAYERS[dst] > LAYERS[src]:
                out.append(f"{rel}:{line}: {src} (layer {LAYERS[src]}) imports {mod} from {dst} (layer {LAYERS[dst]}): "
                           "a package imports only from its own layer or lower")
            for banned in FORBIDDEN.get(src, ()):
                if dst == banned or dst.startswith(banned + "."):
                    out.append(f"{rel}:{line}: {src} imports {mod}: the rig's runtime must not depend on {banned}")
    return out


def package_graph() -> dict[str, set[str]]:
    """Which top-level part (pentabot.X) imports which, from the code."""
    def part(key: str) -> str:
        return ".".join(key.split(".")[:2])

    graph: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        src = owner(module_name(path))
        if src is None:
            continue
        for _, mod in imports(path):
            dst = resolve(mod)
            if dst is not None and part(dst) != part(src):
                graph[part(src)].add(part(dst))
    return graph


def diagram() -> str:
    graph = package_graph()
    parts = sorted({".".join(k.split(".")[:2]) for k in LAYERS}, key=lambda p: (-LAYERS[p], p))
    lines = []
    for p in parts:
        deps = sorted(graph.get(p, ()), key=lambda d: (-LAYERS[d], d))
        lines.append(f"{LAYERS[p]}  {p:<20} -> {', '.join(deps) if deps else '-'}")
    return "\n".join(lines)


def test_no_package_imports_from_a_higher_layer():
    bad = violations()
    assert not bad, "layer rule (README, Layout) broken:\n" + "\n".join(bad)


def test_the_checker_sees_function_level_and_relative_imports(tmp_path, monkeypatch):
    # the rule holds only if the parser finds every import: check it on imports it must catch
    pkg = tmp_path / "pentabot" / "host"
    pkg.mkdir(parents=True)
    (tmp_path / "pentabot" / "__init__.py").write_text("")
    (tmp_path / "pentabot" / "sim").mkdir()
    (tmp_path / "pentabot" / "sim" / "__init__.py").write_text("")
    (tmp_path / "pentabot" / "cli.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "bad.py").write_text("def f():\n    from ..sim import physics\n\n\ndef g():\n    import pentabot.cli\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    monkeypatch.setitem(globals(), "PACKAGE", tmp_path / "pentabot")
    found = violations()
    assert any("bad.py:2:" in v and "must not depend on pentabot.sim" in v for v in found), found
    assert any("bad.py:6:" in v and "layer 4" in v for v in found), found


def test_every_module_is_in_a_layer():
    assert all(owner(module_name(p)) is not None for p in PACKAGE.rglob("*.py"))


if __name__ == "__main__":
    print(diagram())
