"""Let sphinx-gallery show the example scripts' plain-text docstrings as they are.

The scripts of ``examples/`` are command-line programs whose docstrings are plain text
(usage lines, ``|y0| <= 0.05 rad``, bullet lists with ``*``), not reStructuredText with an
underlined title, which sphinx-gallery expects. Rather than rewrite twenty docstrings
in a markup their readers at the terminal do not need, this extension turns each
docstring, when the gallery reads it, into a title (its first paragraph), one line with
the small settings the gallery ran it with (``gallery_settings.GALLERY_ARGV``), and the
rest of the docstring as a literal block, verbatim.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from gallery_settings import GALLERY_ARGV
from sphinx.application import Sphinx


def _escape(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")


def to_rst(docstring: str, name: str) -> str:
    """The gallery page's text for the docstring of ``examples/<name>``."""
    paragraphs = docstring.strip("\n").split("\n\n")
    title = " ".join(line.strip() for line in paragraphs[0].splitlines()).strip()
    title = _escape(title)
    rest = "\n\n".join(paragraphs[1:]).rstrip()
    args = " ".join(GALLERY_ARGV.get(name, []))
    command = f"python examples/{name}" + (f" {args}" if args else "")
    lines = [
        title,
        "=" * max(len(title), 3),
        "",
        f"Run at build time as ``{command}`` (small settings, so that this page takes "
        "seconds; the numbers below are that run's). The full-size command and what the "
        "script prints are in its docstring:",
        "",
    ]
    if rest:
        lines += ["::", ""] + ["    " + line if line.strip() else "" for line in rest.splitlines()]
    return "\n".join(lines) + "\n"


def _patch(module: Any) -> None:
    original = module.split_code_and_text_blocks
    if getattr(original, "_butterfly_robot", False):
        return

    @functools.wraps(original)
    def split(source_file: Any, *args: Any, **kwargs: Any) -> Any:
        result = original(source_file, *args, **kwargs)
        blocks = result[1]
        if blocks and blocks[0].type == "text":
            blocks[0] = blocks[0]._replace(
                content=to_rst(blocks[0].content, Path(source_file).name)
            )
        return result

    split._butterfly_robot = True  # type: ignore[attr-defined]
    module.split_code_and_text_blocks = split


def setup(app: Sphinx) -> dict[str, object]:
    from sphinx_gallery import directives, notebook, py_source_parser

    for module in (py_source_parser, notebook, directives):
        _patch(module)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
