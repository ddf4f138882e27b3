"""Terminal captures: escape sequences and control characters out, lines classified.

A log kept as a terminal capture (``script`` output, a copied terminal) holds the
loop's data lines among shell prompts, build output, the program's messages, ANSI
escape sequences (colours, cursor moves, window titles) and carriage returns. This
module turns such text into classified lines; ``formats`` reads the samples.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["LINE_KINDS", "Capture", "clean_capture", "scan_capture"]

#: Kinds of lines that are not samples (``skipped_by_kind`` in a run's summary).
LINE_KINDS = ("blank", "terminal", "message", "other")

# ESC sequences (ECMA-48), tried in this order at each ESC:
# OSC (window title ``ESC ] 0;... BEL``, or ended by ST ``ESC \``), up to the line end
# if unterminated; DCS/SOS/PM/APC strings; CSI (``ESC [`` parameters, intermediates, a
# final byte: colours ``ESC[01;32m``, erase ``ESC[K``, cursor moves ``ESC[A``, ``ESC[4P``);
# any other escape (``ESC`` intermediates and a final byte: charset, keypad); a lone ESC.
_ESCAPE = re.compile(
    r"\x1b\][^\x07\x1b\n]*(?:\x07|\x1b\\)?"
    r"|\x1b[PX^_][^\x1b\n]*(?:\x1b\\)?"
    r"|\x1b\[[0-?]*[ -/]*[@-~]"
    r"|\x1b[ -/]*[0-~]"
    r"|\x1b"
)
# Other C0 control characters (BEL, backspace, ...) and DEL; tab, LF and CR stay.
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1a\x1c-\x1f\x7f]")
# What comes before a loop's line: a terminal's echo of a control key (``^C``) and a
# ``[tag]`` (``[inf]``, ``[wrn]``); "[ 13%]" of a build is not a tag.
_LEAD = re.compile(r"(?:\^[@-_?]|\s)*(?:\[(\w+)\])?\s*")
# A shell prompt (``user@host:~/dir$``) or the header and footer of ``script``.
_PROMPT = re.compile(r"[\w.-]+@[\w.-]+:\S*\s*[$#]|^Script (?:started|done)\b")


@dataclass(frozen=True)
class Capture:
    """The lines of a capture, classified (line numbers count from 1, at each LF).

    Attributes
    ----------
    bodies : list of str
        The sample candidates: each carriage-return segment that starts with ``t=``
        (or has ``,t=``) after a ``[tag]``, from ``t`` on, in file order.
    body_lines : list of int
        The line of each body.
    kinds : dict
        Lines that hold no sample, by kind (:data:`LINE_KINDS`).
    event_lines : list of int
        Lines that hold no sample and are not blank, in order.
    terminal_lines : list of int
        Shell prompts and ``script`` headers among them.
    open_line : int or None
        The last line if the file ends inside it (no LF after it), else None.
    removed : dict
        ``escape_sequences``, ``control_characters``, ``carriage_returns`` removed.
    """

    bodies: list[str]
    body_lines: list[int]
    kinds: dict[str, int]
    event_lines: list[int]
    terminal_lines: list[int]
    open_line: int | None
    removed: dict[str, int]


def clean_capture(text: str) -> tuple[str, dict[str, int]]:
    """Remove escape sequences and control characters (not LF, CR, tab).

    Returns
    -------
    text : str
        The text with the same line breaks (LF), so line numbers are kept.
    removed : dict
        ``escape_sequences`` and ``control_characters`` removed.
    """
    text, n_esc = _ESCAPE.subn("", text)
    text, n_ctl = _CONTROL.subn("", text)
    return text, {"escape_sequences": n_esc, "control_characters": n_ctl}


def _is_data(body: str) -> bool:
    return re.match(r"t\s*=", body) is not None or ",t=" in body.replace(" ", "")


# The common data line, read in one match: no CR inside, ``t=`` first.
_FAST = re.compile(r"(?:\^[@-_?]|[ \t])*(?:\[\w+\][ \t]*)?(t[ \t]*=[^\r]*)\r?\Z")


def scan_capture(text: str) -> Capture:
    """Clean a (raw) capture and classify its lines.

    A carriage return ends a line's segment: a line ending CR LF is one segment, and a
    CR inside a line (a terminal overwriting from its first column) starts another;
    each segment is read on its own. A segment is a sample candidate when, after a
    terminal's echo of a control key (``^C``) and a ``[tag]``, it starts with ``t=``
    (or has ``,t=``). Other lines are ``blank``, ``terminal`` (a shell prompt, the
    header of ``script``), ``message`` (a ``[tag]`` line without ``t=``, e.g.
    ``[inf] initializing hardware..``) or ``other`` (build output, anything else).
    """
    text, removed = clean_capture(text)
    raw = text.split("\n")
    open_line: int | None = len(raw) if raw[-1] != "" else None
    if open_line is None:
        raw.pop()
    fast = [_FAST.match(line) for line in raw]
    bodies = [m.group(1) for m in fast if m is not None]
    body_lines = [i for i, m in enumerate(fast, start=1) if m is not None]
    kinds = dict.fromkeys(LINE_KINDS, 0)
    events: list[int] = []
    terminal: list[int] = []
    n_cr = text.count("\r")
    extra: list[tuple[int, str]] = []
    for number in [i for i, m in enumerate(fast, start=1) if m is None]:
        line = raw[number - 1]
        segments = line.split("\r")
        tags = False
        found = False
        for seg in segments:
            lead = _LEAD.match(seg)
            body = seg[lead.end() :].strip() if lead else seg.strip()
            if body and _is_data(body):
                extra.append((number, body))
                found = True
            elif lead is not None and lead.group(1) is not None:
                tags = True
        if found:
            continue
        if any(_PROMPT.search(seg) for seg in segments):
            kind = "terminal"
            terminal.append(number)
        elif tags:
            kind = "message"
        elif not line.strip():
            kind = "blank"
        else:
            kind = "other"
        kinds[kind] += 1
        if kind != "blank":
            events.append(number)
    if extra:  # samples found on lines with several segments: put them in file order
        merged = sorted(
            [
                *zip(body_lines, range(len(bodies)), bodies, strict=True),
                *((k, -1, b) for k, b in extra),
            ],
            key=lambda e: e[0],
        )
        body_lines = [e[0] for e in merged]
        bodies = [e[2] for e in merged]
    removed["carriage_returns"] = n_cr
    return Capture(bodies, body_lines, kinds, events, terminal, open_line, removed)
