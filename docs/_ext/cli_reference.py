"""Sphinx directive ``cli-reference``: the command line's reference, from its parser.

The page is built from ``butterfly_robot.cli.main._build_parser`` at every build, so it
shows what ``butterfly-robot --help`` and ``butterfly-robot COMMAND --help`` print, and
cannot drift from them. Each command gets a section (with a label ``cli-COMMAND``) with
its description and its help text as ``--help`` prints it.
"""

from __future__ import annotations

import argparse
import os

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx.application import Sphinx

#: Terminal width the help text is wrapped to (argparse reads ``COLUMNS``).
WIDTH = 90


def _parser() -> argparse.ArgumentParser:
    from butterfly_robot.cli.main import _build_parser

    return _build_parser()


def _commands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices.items())
    return []


def _help(parser: argparse.ArgumentParser) -> str:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH)
    try:
        return parser.format_help()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def _summaries(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


class CliReference(Directive):
    """Insert the top-level help, a table of the commands and a section per command."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        parser = _parser()
        out: list[nodes.Node] = []
        block = nodes.literal_block(text=_help(parser))
        block["language"] = "text"
        out.append(block)
        summaries = _summaries(parser)
        for name, sub in _commands(parser):
            section = nodes.section(ids=[f"cli-{name}"], names=[f"cli-{name}"])
            section += nodes.title(text=f"butterfly-robot {name}")
            summary = summaries.get(name, "")
            if summary:
                section += nodes.paragraph(text=summary)
            text = nodes.literal_block(text=_help(sub))
            text["language"] = "text"
            section += text
            self.state.document.note_implicit_target(section)
            out.append(section)
        return out


def setup(app: Sphinx) -> dict[str, object]:
    app.add_directive("cli-reference", CliReference)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
