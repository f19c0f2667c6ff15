"""The results pages: generated text between a page's markers, hand-written text outside them kept."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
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


def write_report(out: Path, generated: str, page: Path | None, begin: str, end: str, title: str) -> str:
    """
    A suite report's files: ``<out>/tables.md``, and ``page`` between its markers where given (:func:`write_page`).

    :param out: the suite's folder
    :param generated: the report's text
    :param page: the results page (None: none)
    :param begin: the page's opening marker
    :param end: its closing marker
    :param title: the first line of a new page
    :return: ``generated``
    """
    (out / "tables.md").write_text(generated + "\n")
    if page is not None:
        write_page(page, generated, begin, end, title)
    return generated


def report_main(
    write: Callable[[Path, Path | None, Path | None], str], out: Path, description: str, argv: Sequence[str] | None = None
) -> str:
    """
    A report's own command line (``--out``, ``--figure``, ``--page``): ``write`` the suite's report and print it.

    :param write: the report (``write(out, figure, page)``)
    :param out: the default ``--out``
    :param description: the command's help text
    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=out)
    parser.add_argument("--figure", type=Path, default=None, help="the curves' PNG (default: <out>/curves.png)")
    parser.add_argument("--page", type=Path, default=None, help="the results page to fill in between its markers")
    args = parser.parse_args(argv)
    generated = write(args.out, args.figure, args.page)
    print(generated)
    return generated
