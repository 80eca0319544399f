"""Command line of the dual-arm exoskeleton co-simulation: ``exo-cosim COMMAND``.

A thin composition: the engine's subcommands (``cosim.commands``) and the ones that
plug-ins register by entry point (the papers' ``reproduce``, the CAN bridge's ``hil``).
Errors are one line naming what is wrong, with exit code 2."""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from .cosim.commands import COMMANDS
from .cosim.errors import CosimError


def build_parser() -> argparse.ArgumentParser:
    commands = sorted(COMMANDS.all().values(), key=lambda c: (c.order, c.name))
    listing = "\n".join(f"  {c.name:12s} {c.help}" for c in commands)
    parser = argparse.ArgumentParser(prog="exo-cosim", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=f"commands:\n{listing}\n\nErrors are one line with exit code 2.")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in commands:
        p = sub.add_parser(command.name, help=command.help, description=command.description or command.help)
        command.add_arguments(p)
        p.set_defaults(_command=command)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it unwinds as Ctrl-C does: every
    cleanup runs and no partial result is published."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        return args._command.run(args)
    except (CosimError, FileNotFoundError) as e:
        text = str(e).splitlines()[0] if isinstance(e, FileNotFoundError) else str(e)
        print(f"exo-cosim: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        print(f"exo-cosim: interrupted by {name}; nothing partial was published", file=sys.stderr)
        return 128 + (signal.SIGTERM if isinstance(e, Terminated) else signal.SIGINT)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
