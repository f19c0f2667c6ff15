"""The README, CONTRIBUTING.md and the docs pages, checked as a reader uses them.

- The Sphinx site builds with every warning an error, as ``make docs`` builds it.
- Every fenced ``python`` block runs, each in a fresh process in an empty folder, with the checkout's packages first
  on the path. A block that trains is cut through one marker, the step count of its ``.learn(...)`` calls: the test
  replaces the first argument (or ``total_timesteps=``) of every ``.learn`` call with ``SNIPPET_STEPS``, so that a
  page shows the real budget and the test trains a few hundred env steps. A block that needs a file first gets it from
  ``SETUP``; a block that cannot run is listed in ``NOT_RUN`` with why. Blocks are named ``<page>#<heading>``, with
  ``[k]`` for the k-th block under one heading.
- Every command a page prints (``python -m <module>``, ``sb3-demaddpg <command>``, ``python benchmarks/<script>.py``)
  is found by parsing the pages and its ``--help`` runs with exit 0, printing the long options the pages give it.
  Every ``make <target>`` a page prints is a target of the Makefile.
- The relative links of the README and CONTRIBUTING.md reach a file (and a heading, where they name one), and every
  figure of the README's results at a glance is on the page its line links to.
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").rglob("*.md"))]
PAGES = [page for page in PAGES if "_build" not in page.parts]
FENCE = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
ANY_FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)

#: The marker's value: the env steps a ``.learn(...)`` call of a block trains in the test.
SNIPPET_STEPS = 300
#: Code run before a block, in its folder, by block name: what the block reads that a reader has made before.
SETUP = {
    # the model make demo writes (runs/demo/demaddpg_uav8.zip); an untrained one has the same spaces
    "docs/guide/export.md#from-a-trained-model-to-a-uavs-control-module": (
        "from sb3_demaddpg import DEMADDPG, make_cluster_vec_env\n"
        "DEMADDPG('MlpPolicy', make_cluster_vec_env(2, n_uavs=8)).save('runs/demo/demaddpg_uav8.zip')\n"
    ),
}
#: What a block prints, by name, where the page states it in a comment: a line of its output must start with it.
PRINTS = {
    "docs/guide/planner.md#how-far-from-the-best-possible-a-centralised-planner": "8.49",  # 1,000 episodes, about 20 s
}
#: Blocks that are not run, by name, with why. None today: every block of the pages runs.
NOT_RUN: dict[str, str] = {}


def relative(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


def slug(heading: str) -> str:
    """A heading's anchor, as GitHub and MyST (``myst_heading_anchors``) make it."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def python_blocks(page: Path) -> list[tuple[str, int, str]]:
    """The fenced ``python`` blocks of a Markdown page: name, the line each starts on, source."""
    text = page.read_text()
    heading_at = [(text.find(line), name) for line, name in _heading_lines(text)]
    blocks: list[tuple[str, int, str]] = []
    seen: dict[str, int] = {}
    for match in FENCE.finditer(text):
        above = [name for offset, name in heading_at if offset < match.start()]
        name = f"{relative(page)}#{above[-1] if above else ''}"
        seen[name] = seen.get(name, 0) + 1
        if seen[name] > 1:
            name = f"{name}[{seen[name]}]"
        blocks.append((name, text[: match.start()].count("\n") + 2, match[1]))
    return blocks


def _heading_lines(text: str) -> list[tuple[str, str]]:
    """Every Markdown heading outside fences: its line and its anchor."""
    lines, fence = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            fence = not fence
        elif not fence and re.match(r"^#+ ", line):
            lines.append((line, slug(line.lstrip("#"))))
    return lines


ALL_BLOCKS = [block for page in PAGES for block in python_blocks(page)]


def learn_calls(source: str | ast.AST) -> list[ast.Call]:
    """The ``.learn(...)`` calls of a block (its source or its parsed tree)."""
    tree = ast.parse(source) if isinstance(source, str) else source
    return [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "learn"
    ]


def cut_steps(source: str, steps: int = SNIPPET_STEPS) -> str:
    """``source`` with the step count of every ``.learn(...)`` call replaced by ``steps`` (the one marker)."""
    tree = ast.parse(source)
    for call in learn_calls(tree):
        if call.args:
            call.args[0] = ast.Constant(steps)
        for keyword in call.keywords:
            if keyword.arg == "total_timesteps":
                keyword.value = ast.Constant(steps)
    return ast.unparse(ast.fix_missing_locations(tree))


def checkout_env() -> dict[str, str]:
    """The environment of a child process: this checkout's packages first on the path, no display."""
    path = os.pathsep.join([str(ROOT), str(ROOT / "envs"), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path.rstrip(os.pathsep), "MPLBACKEND": "Agg"}


def test_the_pages_hold_training_snippets():
    calls = [call for _, _, block in ALL_BLOCKS for call in learn_calls(block)]
    assert len(calls) >= 4  # the quickstart, any n, MPE2 and the algorithm pages


def test_the_marker_cuts_every_learn_call():
    source = "model.learn(200_000, progress_bar=True)\nother.learn(total_timesteps=10**6)\n"
    assert cut_steps(source, 7) == "model.learn(7, progress_bar=True)\nother.learn(total_timesteps=7)"


@pytest.mark.parametrize("page", PAGES, ids=relative)
def test_every_learn_in_a_snippet_shows_a_progress_bar(page: Path):
    missing = []
    for _, start, block in python_blocks(page):
        for call in learn_calls(block):  # a block that does not parse fails here, naming the page
            progress = [kw.value for kw in call.keywords if kw.arg == "progress_bar"]
            if not (progress and isinstance(progress[0], ast.Constant) and progress[0].value is True):
                missing.append(f"{page.name}:{start + call.lineno - 1}")
    assert not missing, f".learn( without progress_bar=True at {missing}"


@pytest.mark.parametrize("page", PAGES, ids=relative)
def test_every_snippet_that_trains_sets_one_torch_thread(page: Path):
    # torch's default threads run the small networks up to 10x slower on a shared CPU (benchmarks/bench_threads.py)
    missing = [start for _, start, block in python_blocks(page) if learn_calls(block) and "set_num_threads(1)" not in block]
    assert not missing, f"{page.name}: the snippets starting at lines {missing} train without torch.set_num_threads(1)"


def test_the_lists_name_blocks_that_exist():
    names = {name for name, _, _ in ALL_BLOCKS}
    assert set(SETUP) <= names and set(PRINTS) <= names and set(NOT_RUN) <= names


def test_the_rst_pages_hold_no_python_block():
    # the blocks that run are found in the Markdown pages; a Python block belongs in one of those
    holding = [
        relative(page) for page in (ROOT / "docs").rglob("*.rst") if re.search(r"::\s*(python|pycon)", page.read_text())
    ]
    assert not holding, f"Python blocks in reST pages, which the snippet test does not run: {holding}"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "source"), [(name, source) for name, _, source in ALL_BLOCKS], ids=[n for n, _, _ in ALL_BLOCKS]
)
def test_every_python_block_runs(name: str, source: str, tmp_path: Path):
    if name in NOT_RUN:
        pytest.skip(NOT_RUN[name])
    code = SETUP.get(name, "") + cut_steps(source)
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=checkout_env(), capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, f"{name} failed:\n{done.stderr[-4000:]}"
    if name in PRINTS:
        assert re.search(rf"^{re.escape(PRINTS[name])}", done.stdout, re.MULTILINE), f"{name} printed {done.stdout!r}"


# The commands the pages print. A command is found wherever a page shows code: fenced blocks and inline code spans.
_CODE_SPAN = re.compile(r"(?<!`)`([^`]+)`(?!`)")
_COMMAND = re.compile(r"(?P<kind>python -m|python|sb3-demaddpg|make)\s+(?P<what>[\w./-]+)(?P<rest>[^\n`|;&#)]*)")
_WHAT = {  # what each kind of command names, as a page prints it
    "python -m": re.compile(r"sb3_demaddpg(\.\w+)*"),  # not another project's module (pip, pytest, ...)
    "python": re.compile(r"benchmarks/\w+\.py"),
    "sb3-demaddpg": re.compile(r"train|enjoy"),
    "make": re.compile(r"[a-z][\w-]*"),
}
_COMMENT = re.compile(r"(^|\s)#.*$", re.MULTILINE)


def page_code(page: Path) -> list[str]:
    """The code a page shows: each fenced block (continuation lines joined) and each inline code span."""
    text = page.read_text()
    blocks = [_COMMENT.sub("", block).replace("\\\n", " ") for block in ANY_FENCE.findall(text)]
    spans = [span.replace("\n", " ") for span in _CODE_SPAN.findall(ANY_FENCE.sub("", text))]
    return blocks + spans


def printed_commands() -> dict[tuple[str, str], set[str]]:
    """(kind, what) -> the long options given to it, for every command printed on a page.

    ``what`` is the module, script, zoo command or make target; a module's subcommand (a bare word after it, as in
    ``python -m sb3_demaddpg.zoo train``) is part of it.
    """
    found: dict[tuple[str, str], set[str]] = {}
    for page in PAGES:
        for code in page_code(page):
            for match in _COMMAND.finditer(code):
                kind, what, rest = match["kind"], match["what"], match["rest"]
                if not _WHAT[kind].fullmatch(what):
                    continue
                subcommand = re.match(r"\s+([a-z][a-z0-9_]*)(?=\s|$)", rest)
                if kind == "python -m" and subcommand:
                    what, rest = f"{what} {subcommand[1]}", rest[subcommand.end() :]
                options = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", rest))
                found.setdefault((kind, what), set()).update(options)
    return found


COMMANDS = printed_commands()
HELP_COMMANDS = sorted(command for command in COMMANDS if command[0] != "make")
_HELP_DRIVER = """
import contextlib, importlib.metadata, io, json, runpy, sys
results = {}
for kind, what in json.loads(sys.argv[1]):
    out = io.StringIO()
    code = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            if kind == "python -m":
                module, *subcommand = what.split()
                sys.argv = [module, *subcommand, "--help"]
                runpy.run_module(module, run_name="__main__", alter_sys=True)
            elif kind == "python":
                sys.argv = [what, "--help"]
                runpy.run_path(what, run_name="__main__")
            else:
                (script,) = importlib.metadata.entry_points(group="console_scripts", name=kind)
                sys.argv = [kind, what, "--help"]
                script.load()()
        except SystemExit as exit:
            code = exit.code or 0
        except BaseException as error:
            code = f"{type(error).__name__}: {error}"
    results[f"{kind} {what}"] = [code, out.getvalue()]
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def help_outputs() -> dict[str, list]:
    """Each printed command's ``--help``: exit code and output, all in one process (the imports shared)."""
    done = subprocess.run(
        [sys.executable, "-c", _HELP_DRIVER, json.dumps(HELP_COMMANDS)],
        cwd=ROOT,
        env=checkout_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_the_pages_print_commands():
    kinds = {kind for kind, _ in COMMANDS}
    assert kinds == {"python -m", "python", "sb3-demaddpg", "make"}
    assert len(HELP_COMMANDS) >= 20


@pytest.mark.slow
@pytest.mark.xdist_group("doc_commands")
@pytest.mark.parametrize("command", HELP_COMMANDS, ids=lambda command: f"{command[0]} {command[1]}")
def test_every_printed_command_has_a_help(command: tuple[str, str], help_outputs: dict[str, list]):
    code, output = help_outputs[" ".join(command)]
    assert code == 0 and "usage:" in output, f"{' '.join(command)} --help exited with {code}:\n{output[-3000:]}"
    unknown = sorted(option for option in COMMANDS[command] if not re.search(rf"{option}(?![\w-])", output))
    assert not unknown, f"the pages give {' '.join(command)} options its --help does not list: {unknown}"


def test_every_printed_make_target_exists():
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), flags=re.MULTILINE))
    printed = {what for kind, what in COMMANDS if kind == "make"}
    assert printed, "no make command found on the pages"
    assert printed <= targets, f"make targets printed on the pages but not in the Makefile: {sorted(printed - targets)}"


# Links of the two pages outside the Sphinx site (the site's own links are checked by its build)
_INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
_REFERENCE = re.compile(r"^\[[^\]]+\]:\s*(\S+)", re.MULTILINE)


def anchors(page: Path) -> set[str]:
    return {name for _, name in _heading_lines(page.read_text())}


@pytest.mark.parametrize("page", [ROOT / "README.md", ROOT / "CONTRIBUTING.md"], ids=relative)
def test_the_links_of_the_top_pages_resolve(page: Path):
    text = ANY_FENCE.sub("", page.read_text())
    broken = []
    for target in _INLINE_LINK.findall(text) + _REFERENCE.findall(text):
        if re.match(r"[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists() or (anchor and file.suffix == ".md" and anchor not in anchors(file)):
            broken.append(target)
    assert not broken, f"{page.name}: links to nothing: {broken}"


def test_the_readme_stays_short():
    # what a newcomer reads first; the rest is a page of docs/ (CONTRIBUTING.md says where each section went)
    text = (ROOT / "README.md").read_text()
    long_lines = [number for number, line in enumerate(text.splitlines(), start=1) if len(line) > 120]
    assert len(text.splitlines()) <= 250 and len(text.encode()) <= 20 * 1024 and not long_lines, long_lines


def glance_items() -> list[str]:
    """The README's results at a glance: each table row and each bullet, joined onto one line."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Results at a glance\n", 1)[1].split("\n## ", 1)[0]
    items: list[str] = []
    for line in section.splitlines():
        if line.startswith(("| ", "- ")):
            items.append(line)
        elif line.startswith("  ") and items:
            items[-1] += " " + line.strip()
    references = dict(re.findall(r"^\[([^\]]+)\]:\s*(\S+)", text, flags=re.MULTILINE))
    resolved = []
    for item in items:
        for label, path in references.items():
            item = item.replace(f"][{label}]", f"]({path})")
        resolved.append(item)
    return [item for item in resolved if "](docs/" in item]


def test_the_results_at_a_glance_are_copied_from_their_pages():
    items = glance_items()
    assert len(items) >= 5
    missing = []
    for item in items:
        page = (ROOT / re.search(r"\]\((docs/[^)#]+)", item)[1]).read_text()
        figures = re.findall(r"-?\d+\.\d+ \[-?\d+\.\d+, -?\d+\.\d+\]|-?\d+\.\d+", item)
        missing += [f"{figure} ({item[:40]}...)" for figure in figures if figure not in page]
    assert not missing, f"figures of the README's results at a glance not on their pages: {missing}"


@pytest.mark.slow
def test_the_docs_build_with_warnings_as_errors(tmp_path: Path):
    source_and_out = [str(ROOT / "docs"), str(tmp_path / "html")]
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-b",
            "html",
            "-W",
            "--keep-going",
            "-q",
            "-d",
            str(tmp_path / "doctrees"),
            *source_and_out,
        ],
        env=checkout_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"sphinx-build -W failed:\n{done.stderr[-6000:]}"
    assert (tmp_path / "html" / "api" / "uav_cluster.html").exists()
