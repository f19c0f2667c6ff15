"""The shape of the code of one or more work trees, side by side: where a restructuring moved the house.

For each tree: Python files per package folder (``sb3_demaddpg`` and ``envs/uav_cluster``), the longest function and
the number over 60 lines, the functions over McCabe complexity 10 (ruff's C901 at ``max-complexity = 10``), the
import circles among the packages' modules (every ``import`` of a module that runs, at module level or inside a
function; not those under ``if TYPE_CHECKING:``), the
README's lines and bytes, and the modules a wheel holds (the ``.py`` files of setup.cfg's packages).

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/house_figures.py /tmp/old_rev .
"""

from __future__ import annotations

import argparse
import ast
import configparser
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

PACKAGES = {"sb3_demaddpg": Path("sb3_demaddpg"), "uav_cluster": Path("envs/uav_cluster")}


def modules(tree: Path) -> dict[str, Path]:
    """Every module of the two packages by its dotted name."""
    out = {}
    for package, folder in PACKAGES.items():
        for path in sorted((tree / folder).rglob("*.py")):
            parts = path.relative_to(tree / folder).with_suffix("").parts
            name = ".".join((package, *parts[:-1])) if parts[-1] == "__init__" else ".".join((package, *parts))
            out[name] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """
    The package modules ``name`` imports when it runs (``from a import b`` counts ``a.b`` where that is a module, else
    ``a``; imports under ``if TYPE_CHECKING:`` are left out).
    """
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    module = ast.parse(path.read_text())
    typing_only = {
        id(inner)
        for node in ast.walk(module)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for inner in ast.walk(node)
    }
    for node in (n for n in ast.walk(module) if id(n) not in typing_only):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package.split(".")[: len(package.split(".")) - node.level + 1], *filter(None, [base])])
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {m for m in found if m in known and m != name}


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    """The modules ``start`` imports, directly or through others."""
    seen: set[str] = set()
    todo = list(graph[start])
    while todo:
        node = todo.pop()
        if node not in seen:
            seen.add(node)
            todo.extend(graph[node])
    return seen


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: the groups of more than one module that each reach every other."""
    reach = {node: reachable(graph, node) for node in graph}
    groups = {tuple(sorted({node} | {other for other in reach[node] if node in reach[other]})) for node in graph}
    return sorted(list(group) for group in groups if len(group) > 1)


def functions(paths: list[Path]) -> list[tuple[int, str]]:
    """Every function's length in lines and its name."""
    out = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno is not None
                out.append((node.end_lineno - node.lineno + 1, f"{path.name}:{node.name}"))
    return out


def complex_functions(tree: Path) -> list[str]:
    """The functions over McCabe 10, as ruff reports them."""
    command = [
        sys.executable, "-m", "ruff", "check", "--isolated", "--select", "C901", "--config", "lint.mccabe.max-complexity = 10",
        "--output-format", "json", *(str(tree / folder) for folder in PACKAGES.values()),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True)
    return [item["message"] for item in json.loads(done.stdout or "[]")]


def wheel_modules(tree: Path) -> int:
    """The ``.py`` files of setup.cfg's packages (what the wheel holds)."""
    config = configparser.ConfigParser()
    config.read(tree / "setup.cfg")
    lines = config["options"].get("package_dir", "").strip().splitlines()
    mapped = {key.strip(): value.strip() for key, _, value in (line.partition("=") for line in lines if "=" in line)}
    count = 0
    for package in config["options"]["packages"].split():
        top, _, rest = package.partition(".")
        folder = Path(mapped.get(top, top)) / rest.replace(".", "/")
        count += len(list((tree / folder).glob("*.py")))
    return count


def figures(tree: Path) -> dict[str, str]:
    """The figures of one tree, as table cells."""
    found = modules(tree)
    known = set(found)
    graph = {name: imports(name, path, known) for name, path in found.items()}
    lengths = sorted(functions(list(found.values())), reverse=True)
    per_folder = Counter(str(path.parent.relative_to(tree)) for path in found.values())
    readme = (tree / "README.md").read_bytes()
    rings = circles(graph)
    return {
        "Python files per folder": "<br>".join(f"{folder}: {n}" for folder, n in sorted(per_folder.items())),
        "longest function": f"{lengths[0][1]}, {lengths[0][0]} lines",
        "functions over 60 lines": str(sum(n > 60 for n, _ in lengths)),
        "functions over McCabe 10": str(len(complex_functions(tree))),
        "import circles": str(len(rings)) + "".join(f"<br>{' <-> '.join(ring)}" for ring in rings),
        "README lines, bytes": f"{len(readme.splitlines())}, {len(readme):,}",
        "wheel modules": str(wheel_modules(tree)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("trees", nargs="+", type=Path, help="work trees, in the table's column order")
    args = parser.parse_args()
    columns = [figures(tree.resolve()) for tree in args.trees]
    print("| | " + " | ".join(str(tree) for tree in args.trees) + " |")
    print("|---|" + "---|" * len(columns))
    for key in columns[0]:
        print(f"| {key} | " + " | ".join(column[key] for column in columns) + " |")


if __name__ == "__main__":
    main()
