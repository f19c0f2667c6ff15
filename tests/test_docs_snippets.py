"""The Python snippets of the README and the docs pages: every one parses, and every one that trains shows progress."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


def python_blocks(page: Path) -> list[tuple[int, str]]:
    """The fenced ``python`` blocks of a Markdown page, with the line each starts on."""
    text = page.read_text()
    return [(text[: match.start()].count("\n") + 2, match[1]) for match in FENCE.finditer(text)]


def learn_calls(source: str) -> list[ast.Call]:
    return [
        node
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "learn"
    ]


def test_the_pages_hold_training_snippets():
    calls = [call for page in PAGES for _, block in python_blocks(page) for call in learn_calls(block)]
    assert len(calls) >= 4  # the quickstart, any n, MPE2 and the algorithm pages


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(ROOT)))
def test_every_learn_in_a_snippet_shows_a_progress_bar(page: Path):
    missing = []
    for start, block in python_blocks(page):
        for call in learn_calls(block):  # a block that does not parse fails here, naming the page
            progress = [kw.value for kw in call.keywords if kw.arg == "progress_bar"]
            if not (progress and isinstance(progress[0], ast.Constant) and progress[0].value is True):
                missing.append(f"{page.name}:{start + call.lineno - 1}")
    assert not missing, f".learn( without progress_bar=True at {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(ROOT)))
def test_every_snippet_that_trains_sets_one_torch_thread(page: Path):
    # torch's default threads run the small networks up to 10x slower on a shared CPU (benchmarks/bench_threads.py)
    missing = [start for start, block in python_blocks(page) if learn_calls(block) and "set_num_threads(1)" not in block]
    assert not missing, f"{page.name}: the snippets starting at lines {missing} train without torch.set_num_threads(1)"
