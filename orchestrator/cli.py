"""Command line of the dual-arm exoskeleton co-simulation: ``exo-cosim COMMAND``.

A thin composition: the engine's subcommands (``cosim.commands``) and the ones that
plug-ins register by entry point (the papers' ``reproduce``, the CAN bridge's ``hil``).
Errors are one line naming what is wrong, with exit code 2: every ``CosimError``, and
every refusal of the operating system (an ``OSError`` with an errno: a path too long,
not a folder, no permission, a full disk) that no command caught first, as the path
and the reason. Once a command's scenario has loaded, its errors name the scenario
file. Control characters in them are escaped (``errors.escape``). This module imports
only the standard library's light modules: the engine (numpy, fmpy: about half a second)
is imported inside ``main``, so that a Ctrl-C or SIGTERM while it loads is the same one
line as any other interrupt, not a traceback."""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

INTERRUPTED = "exo-cosim: interrupted by {}; nothing partial was published"


def build_parser() -> argparse.ArgumentParser:
    from .cosim.commands import COMMANDS
    commands = sorted(COMMANDS.all().values(), key=lambda c: (c.order, c.name))
    parser = argparse.ArgumentParser(prog="exo-cosim", description=__doc__.splitlines()[0],
                                     epilog="Errors are one line with exit code 2.")
    parser.add_argument("--version", action=_Version, nargs=0, help="print the version and the git revision, and exit")
    sub = parser.add_subparsers(dest="command", required=True, title="commands", metavar="COMMAND")
    for command in commands:
        p = sub.add_parser(command.name, help=command.help, description=command.description or command.help)
        command.add_arguments(p)
        p.set_defaults(_command=command)
    return parser


class _Version(argparse.Action):
    """``--version``, looked up only when asked for (the revision costs two git calls)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {_version()}")
        parser.exit()


def _version() -> str:
    """The installed distribution's version, and the source's git revision when known."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        number = version("exo-cosim")
    except PackageNotFoundError:
        number = "(not installed)"
    from .cosim import git_revision
    revision = git_revision()
    return f"{number} (git {revision})" if revision and revision != "unknown" else number


def _message(e: BaseException) -> str:
    from .cosim.errors import CosimError
    from .cosim.userpaths import reason
    if isinstance(e, CosimError) or not isinstance(e, OSError):
        return str(e)
    if e.errno is None:
        return str(e).splitlines()[0] if str(e) else type(e).__name__
    paths = " -> ".join(str(f) for f in (e.filename, e.filename2) if f is not None)
    return f"{paths}: {reason(e)}" if paths else reason(e)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it unwinds as Ctrl-C does: every
    cleanup runs and no partial result is published."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _while_loading(signum, frame):
    """A signal while the command line loads (imports, parsing): nothing has started,
    so there is nothing to unwind, and unwinding could not be trusted (an interrupt
    inside a C extension's import, numpy's, comes out as an ImportError): the one line,
    and out at once."""
    try:
        sys.stderr.write(INTERRUPTED.format(signal.Signals(signum).name) + "\n")
        sys.stderr.flush()
    finally:
        os._exit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers[signal.SIGTERM] = signal.signal(signal.SIGTERM, _while_loading)
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # ignored from the start (a background job): stays
            handlers[signal.SIGINT] = signal.signal(signal.SIGINT, _while_loading)
    try:
        try:
            from .cosim.errors import CosimError, escape
            args = build_parser().parse_args(argv)
        finally:  # from here on a signal unwinds through the command's clean-up
            for sig, previous in handlers.items():
                signal.signal(sig, _on_sigterm if sig == signal.SIGTERM else previous)
        try:
            return args._command.run(args)
        except (CosimError, OSError) as e:
            if isinstance(e, OSError) and e.errno is None and not isinstance(e, FileNotFoundError):
                raise  # raised by the program itself, not the OS: a bug, with its traceback
            text = escape(_message(e))
            source = getattr(args, "_scenario_source", None)  # set once the command's scenario loaded
            if source is not None and escape(source) not in text:
                text = f"{escape(source)}: {text}"  # e.g. a component's error: it names its instance, not the file
            print(f"exo-cosim: error: {text}", file=sys.stderr)
            return 2
    except KeyboardInterrupt as e:
        name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        print(INTERRUPTED.format(name), file=sys.stderr)
        return 128 + (signal.SIGTERM if isinstance(e, Terminated) else signal.SIGINT)
    finally:
        if signal.SIGTERM in handlers:
            signal.signal(signal.SIGTERM, handlers[signal.SIGTERM])
