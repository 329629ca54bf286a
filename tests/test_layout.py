"""The package's rooms and the direction of their imports: every arrow runs down, so there is no circle.

A room is a top-level module or subpackage of ``graphmatic_pl``. Imports are read from the source (also those
inside functions), so a lazy import that runs back up counts as much as one at the top.
"""

import ast
from pathlib import Path

import graphmatic_pl

#: Rooms by layer, lowest first: a room may import from its own layer's rooms only if listed in SIDEWAYS,
#: and from every lower layer.
LAYERS = [
    {"(root)", "errors"},  # the version and the one error a user can cause
    {"_compat", "paper", "config_files"},  # library internals, the paper's tables, the bundled configs
    {"kinematics"},  # D-H tables, chains, poses
    {"data"},  # sampling, collision, storage, graph features, datasets
    {"models", "metrics"},  # the layer and module; the metrics callback
    {"analyze", "run_folder", "ik"},  # figures of a run; the records of a run folder; the learned IK solver
    {"experiments", "symbolic"},  # the runner, the paper's grid, its report; symbolic distillation of a run
    {"cli"},  # the command line, on top
    {"__main__"},
]
SIDEWAYS: set[tuple[str, str]] = set()
#: The root re-exports the public API lazily (PEP 562 ``__getattr__``): ``graphmatic_pl.solve`` imports its room on
#: first use, so ``import graphmatic_pl`` (which every module's import runs) stays light. The only upward arrows.
FACADE = {("__init__.py", "(root)", "ik")}
PACKAGE = Path(graphmatic_pl.__file__).parent


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def _is_room(name: str) -> bool:
    return (PACKAGE / name).is_dir() or (PACKAGE / f"{name}.py").is_file()


def imports() -> set[tuple[str, str, str]]:
    """``(file, from room, to room)`` of every import between two rooms of the package."""
    out = set()
    for path in PACKAGE.rglob("*.py"):
        module = ".".join(("graphmatic_pl", *path.relative_to(PACKAGE).with_suffix("").parts))
        module = module.removesuffix(".__init__")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("graphmatic_pl"):
                # `from graphmatic_pl import ik` imports the room ik, not the root
                targets = ([f"graphmatic_pl.{a.name}" if _is_room(a.name) else node.module for a in node.names]
                           if node.module == "graphmatic_pl" else [node.module])
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names if a.name.startswith("graphmatic_pl")]
            else:
                continue
            for target in targets:
                if _room(module) != _room(target):
                    out.add((str(path.relative_to(PACKAGE)), _room(module), _room(target)))
    return out


def test_every_room_has_a_layer():
    rooms = {_room(".".join(("graphmatic_pl", *p.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(
        ".__init__")) for p in PACKAGE.rglob("*.py")}
    assert rooms <= set().union(*LAYERS), rooms - set().union(*LAYERS)


def test_no_import_runs_back_up_or_sideways():
    layer = {room: k for k, rooms in enumerate(LAYERS) for room in rooms}
    wrong = sorted((f, a, b) for f, a, b in imports() - FACADE
                   if layer[b] > layer[a] or (layer[b] == layer[a] and (a, b) not in SIDEWAYS))
    assert not wrong, wrong


def test_the_check_sees_a_lazy_import(tmp_path, monkeypatch):
    # A negative control: an import inside a function, from data up to metrics, is found.
    fake = tmp_path / "graphmatic_pl"
    (fake / "data").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "data" / "__init__.py").write_text("def f():\n    from graphmatic_pl.metrics.callback import x\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    assert ("data/__init__.py", "data", "metrics") in imports()


def test_the_check_sees_a_room_imported_from_the_root(tmp_path, monkeypatch):
    # A negative control: `from graphmatic_pl import data` inside kinematics is an import of the room data.
    fake = tmp_path / "graphmatic_pl"
    for room in ("kinematics", "data"):
        (fake / room).mkdir(parents=True)
        (fake / room / "__init__.py").write_text("")
    (fake / "__init__.py").write_text("")
    (fake / "kinematics" / "x.py").write_text("from graphmatic_pl import data, __version__\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    assert imports() == {("kinematics/x.py", "kinematics", "data"), ("kinematics/x.py", "kinematics", "(root)")}


def test_the_facade_is_the_roots_only_upward_import():
    assert {(f, a, b) for f, a, b in imports() if a == "(root)"} == FACADE
