"""``exo-cosim view [PATH ...]``: runs, sweeps and reproduce reports in a browser, served by
a bokeh server on the loopback interface (a free port; the address is printed; Ctrl-C ends
it), or with ``--static OUT.html`` written as one self-contained file."""
from __future__ import annotations

import sys
from pathlib import Path

from ..cosim.commands import Command

ADDRESS = "127.0.0.1"   # loopback only: the page reads the user's files


class View(Command):
    name, order = "view", 40
    help = "look at runs, sweeps and reproduce reports in a browser (bokeh)"
    description = ("Serve a page over result folders (a run's results.csv or results.parquet, a sweep's "
                   "runs.parquet, a reproduce report.md): choose signals, overlay runs, see their events on the time axis; filter a sweep's "
                   "table and plot a metric against its axes; the papers' tables beside ours. Served on 127.0.0.1 "
                   "at a free port; --static writes the page as one HTML file instead.")

    def add_arguments(self, parser):
        parser.add_argument("paths", nargs="*", type=Path, metavar="PATH",
                            help="run folders (overlaid), sweep folders, reproduce folders (default: every one in "
                            "results/ and its subfolders)")
        parser.add_argument("--signal", action="append", default=[], metavar="NAME",
                            help="a signal to show at first (repeatable; default: the first recorded)")
        parser.add_argument("--static", type=Path, metavar="OUT.html",
                            help="write the page as one self-contained HTML file (no server, no network)")
        parser.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a free one)")

    def run(self, args):
        from ..cosim import escape, output_file
        from .results import ResultError, Run, found_under, open_result
        results = []
        for path in args.paths or found_under(Path("results")):
            try:
                result = open_result(path)
                if isinstance(result, Run):  # what the first page needs, in one pass: a bad file is refused now
                    first = [n for n in args.signal if n in result.signal_names] or result.signal_names[:1]
                    result.signals(result.signal_names if args.static else [*first, *result.flag_names])
                results.append(result)
            except ResultError as e:
                print(f"exo-cosim: error: {escape(str(e))}", file=sys.stderr)
                results.append(e)

        def report(message: str) -> None:
            print(f"exo-cosim: error: {escape(message)}", file=sys.stderr)

        bad = any(isinstance(r, ResultError) for r in results)
        if args.static is not None:
            output_file(args.static, "--static")
            write_static(results, args.static, report=report, signals=args.signal)
            print(f"page: {escape(args.static)}")
            return 2 if bad else 0
        serve(results, port=args.port, report=report, signals=args.signal)
        return 0


def write_static(results: list, out: Path, *, report, signals) -> None:
    from bokeh.document import Document
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    from ..cosim import atomic_path
    from .page import build
    doc = Document()
    build(doc, results, live=False, report=report, signals=signals)
    with atomic_path(Path(out)) as tmp:
        tmp.write_text(file_html(doc, INLINE, "exo-cosim view"))


def serve(results: list, *, port: int, report, signals) -> None:
    """Serve the page until Ctrl-C (or SIGTERM), which the CLI reports as it does for
    any command; the server's sockets are closed on the way out."""
    import socket

    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    from .page import build
    if port == 0:  # the origin the page's websocket is allowed from names the port, so it is chosen first
        with socket.socket() as s:
            s.bind((ADDRESS, 0))
            port = s.getsockname()[1]
    app = Application(FunctionHandler(lambda doc: build(doc, results, live=True, report=report, signals=signals)))
    server = Server({"/": app}, address=ADDRESS, port=port, num_procs=1,
                    allow_websocket_origin=[f"{ADDRESS}:{port}", f"localhost:{port}"])
    server.start()
    print(f"exo-cosim view: http://{ADDRESS}:{port}/ (Ctrl-C to stop)", flush=True)
    try:
        server.io_loop.start()
    except KeyboardInterrupt:   # Ctrl-C (or SIGTERM, as the CLI raises it) is how the page is closed
        print("exo-cosim view: stopped", flush=True)
    finally:
        server.stop()
        server.io_loop.close(all_fds=False)
