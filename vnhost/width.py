"""Prose wrapped to the terminal's width: the one helper every line vnhost prints for a person goes through.

Summaries and results on stdout (``echo``), diagnostics on stderr (``logs.Formatter``), the prompts
and advice of a calibration at a terminal (``ui``), and click's usage errors (``cli.main``) are
wrapped at spaces to the width of the terminal they go to; a word longer than the line (a path, a
URL) is left whole and overflows, since a cut path cannot be copied. The width is the terminal's
when the stream is one (measured at each call, so a resized window is followed), else ``COLUMNS``
when set (as shells and test harnesses set it), else none: a file, a pipe or the journal gets each
line whole, as scripts reading it expect. JSON is data, not prose, and is never wrapped. Light on
purpose (no numpy, no click): every command imports it.
"""

import os
import sys
import textwrap

INDENT = "  "     # continuation lines of a wrapped line, under its first word


def columns(stream=None):
    """The width to wrap ``stream``'s lines to (default stdout), or None for no wrapping."""
    stream = stream or sys.stdout
    try:
        if stream.isatty():
            width = os.get_terminal_size(stream.fileno()).columns
            if width > 0:
                return width
    except (AttributeError, ValueError, OSError):
        pass
    given = os.environ.get("COLUMNS", "")
    return int(given) if given.isdigit() and int(given) > 0 else None


def wrap(text, width, indent=INDENT):
    """``text`` with each of its lines wider than ``width`` wrapped at spaces, its continuation lines
    indented as the line is plus ``indent``; words are never cut (a longer one stands alone on its
    line). ``width`` None: unchanged."""
    if width is None:
        return text
    out = []
    for line in text.split("\n"):
        if len(line) <= width:
            out.append(line)
            continue
        lead = line[:len(line) - len(line.lstrip())]
        out.extend(textwrap.wrap(line, max(width, len(lead + indent) + 1), subsequent_indent=lead + indent,
                                 break_long_words=False, break_on_hyphens=False) or [line])
    return "\n".join(out)


def echo(text, stream=None):
    """Print ``text`` (prose) to ``stream`` (stdout), wrapped to its width."""
    stream = stream or sys.stdout
    stream.write(wrap(text, columns(stream)) + "\n")
    stream.flush()
