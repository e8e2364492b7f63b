"""The shape of the code: imports only go down, and one module spells the agent folder's file names."""

from __future__ import annotations

import ast
from pathlib import Path

from agents import folder

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("ddct_gym", "baselines", "agents")
SCRIPTS = ("train", "evaluate", "sweep", "benchmarks", "analysis", "tests")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _library_modules() -> dict[str, Path]:
    return {_module_name(p): p for package in LIBRARY for p in sorted((ROOT / package).rglob("*.py"))}


def _imported(path: Path) -> set[str]:
    """Every module a file imports, at its top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _import_graph() -> dict[str, set[str]]:
    modules = _library_modules()
    graph = {}
    for name, path in modules.items():
        deps = set()
        for imported in _imported(path):
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != name and not name.startswith(imported + "."):  # not its own package
                deps.add(imported)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                found.append([*stack[stack.index(dep):], dep])
            elif dep not in state:
                visit(dep)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


def test_the_library_has_no_import_cycles():
    graph = _import_graph()
    assert {"agents.loading", "agents.gated", "agents.training", "agents.config"} <= set(graph)
    assert _cycles(graph) == []


def test_the_file_name_check_sees_a_path_and_not_prose():
    assert _names_a_file("config.json") and _names_a_file("runs/a/progress.csv") and _names_a_file("_steps.pth")
    assert not _names_a_file("none of the folders has a progress.csv") and not _names_a_file("ddct_policy.pth")


def test_the_cycle_search_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c", "a"]]


def test_the_library_never_imports_a_script():
    for name, path in _library_modules().items():
        scripts = {m for m in _imported(path) if m.split(".")[0] in SCRIPTS}
        assert not scripts, f"{name} imports {scripts}"


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """The string literals of a file's code (docstrings left out), with their lines."""
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
                  and node.body and isinstance(node.body[0], ast.Expr)
                  and isinstance(node.body[0].value, ast.Constant)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings]


FOLDER_NAMES = (folder.CONFIG_FILE, folder.POLICY_FILE, folder.NORMALIZATION_FILE, folder.TRAINING_STATE_FILE,
                folder.SB3_MODEL_FILE, folder.LEGACY_NORMALIZATION_FILE, folder.PROGRESS_FILE,
                folder.TRIMMED_PROGRESS_FILE, folder.TRACEBACK_FILE, folder.LEARNING_CURVE_FILE, folder.CHECKPOINTS_DIR)


def _names_a_file(text: str) -> bool:
    """Whether a string literal is (the end of) a path of the agent folder, or a checkpoint's name part."""
    return (any(text == name or text.endswith("/" + name) for name in FOLDER_NAMES)
            or text.startswith(("_steps.", "_vecnormalize_")))


def test_only_the_folder_module_spells_the_agent_folders_file_names():
    sources = [p for package in (*LIBRARY, "analysis", "benchmarks") for p in sorted((ROOT / package).rglob("*.py"))]
    sources += [ROOT / f"{script}.py" for script in ("train", "evaluate", "sweep")]
    home = ROOT / "agents" / "folder.py"
    assert sum(_names_a_file(text) for _, text in _code_strings(home)) >= len(FOLDER_NAMES)
    spelled = [f"{path.relative_to(ROOT)}:{line}: {text!r}" for path in sources if path != home
               for line, text in _code_strings(path) if _names_a_file(text)]
    assert spelled == []
