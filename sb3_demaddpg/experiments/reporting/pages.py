"""The results pages: generated text between a page's markers, hand-written text outside them kept."""

from __future__ import annotations

from pathlib import Path


def write_page(page: Path, generated: str, begin: str, end: str, title: str) -> None:
    """
    Put ``generated`` between the page's markers; a page without them gets them at its end.

    :param page: the markdown page (made with ``title`` if missing)
    :param generated: the text between the markers
    :param begin: the opening marker
    :param end: the closing marker
    :param title: the first line of a new page
    """
    text = page.read_text() if page.is_file() else f"{title}\n\n"
    block = f"{begin}\n{generated}\n{end}"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(text)
