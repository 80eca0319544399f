"""Exception types of the engine. Each carries the context a user needs: which
component, which call and when, or which file and which field."""
from __future__ import annotations

from pathlib import Path


def escape(text) -> str:
    """`text` with every character that is not printable escaped, as Python writes it in
    a string literal (``\\n``, ``\\x1b``, ``\\u202e``); a byte that was not UTF-8 in a
    file name (a lone surrogate, ``os.fsdecode``) as ``\\xNN``. The one helper for
    user text in a message: a name with a newline or a terminal escape stays on the
    error's one line and cannot rewrite the terminal. Plain text is returned as is."""
    text = str(text)
    if text.isprintable():
        return text
    out = []
    for c in text:
        if c.isprintable():
            out.append(c)
            continue
        code = ord(c)
        if 0xDC80 <= code <= 0xDCFF:  # surrogateescape: the byte itself
            out.append(f"\\x{code - 0xDC00:02x}")
        elif c in "\n\r\t":
            out.append({"\n": "\\n", "\r": "\\r", "\t": "\\t"}[c])
        elif code < 0x100:
            out.append(f"\\x{code:02x}")
        elif code < 0x10000:
            out.append(f"\\u{code:04x}")
        else:
            out.append(f"\\U{code:08x}")
    return "".join(out)


def one_line(e: BaseException) -> str:
    """An exception's message as one line: its lines joined, so that what comes after the
    first is kept (lxml's message of a character out of range ends its first line there and
    puts the line and column on the next); its type's name if it has none."""
    text = " ".join(line.strip() for line in str(e).splitlines() if line.strip())
    return text.replace(" ,", ",") if text else type(e).__name__


def schema_error(e: BaseException) -> str | None:
    """fmpy's validation error as one line, or None if `e` is none: fmpy raises a heading
    ("Failed to validate ...:") over one line per schema error; the first of them names the
    element, the attribute and why, and the others are counted."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    if len(lines) < 2 or not lines[0].startswith("Failed to validate"):
        return None
    more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
    return f"{lines[1].lstrip('- ')}{more}"


class CosimError(Exception):
    """Base of every error of the engine and of its plug-ins. Its message is one line:
    whatever it quotes (a file name, an instance name, a key, a value, a component's
    log) is escaped (``escape``) when the error is made."""

    def __init__(self, *args):
        if len(args) == 1 and isinstance(args[0], str):
            args = (escape(args[0]),)
        super().__init__(*args)


class ComponentError(CosimError):
    """A component call failed. Names the instance, the call and the simulation time,
    and carries the messages the component logged."""

    def __init__(self, instance: str, call: str, time: float | None, detail: str = "",
                 messages: list[str] | None = None):
        self.instance, self.call, self.time = instance, call, time
        self.messages = list(messages or [])
        where = f"{instance}: {call}" + (f" at t = {time:.6g} s" if time is not None else "")
        text = where + (f": {detail}" if detail else "")
        if self.messages:  # on the same line: an error is one line
            text += " (" + "; ".join(m.strip() for m in self.messages) + ")"
        super().__init__(text)


class UnknownPortError(CosimError):
    """A port or parameter name does not exist on a component."""


class ScenarioError(CosimError):
    """A file (scenario, plug-in table, sweep) is malformed. The message names the
    file, the field and the reason."""

    def __init__(self, source: str | Path, field_name: str, reason: str):
        self.source, self.field, self.reason = str(source), field_name, reason
        super().__init__(f"{source}: {field_name}: {reason}")  # the attributes keep the names as written


class NotFoundError(CosimError):
    """A file the engine needs (an FMU, the native library, a scenario) is in none of
    the places it looks; the message lists them."""


class PathError(CosimError):
    """A path the user named cannot be used: the operating system refused it (its
    errno's text and name: ``File name too long (ENAMETOOLONG)``), or it is not what it
    should be (a folder where a file belongs). Names what the path was for, the path and
    the reason (``userpaths``)."""

    def __init__(self, path, reason: str, what: str = ""):
        self.path, self.reason, self.what = path, reason, what
        super().__init__(f"{what} {path}: {reason}" if what else f"{path}: {reason}")
