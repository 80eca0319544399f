"""The page of ``exo-cosim view``, one bokeh Document built from the results
(``results``): a tab of runs, one per sweep, one per reproduce folder, and a line per path
that is no result.

Served (``live=True``), the page reads a signal only when it is chosen, and decimates
again for the window on every zoom (``decimate.min_max``); a sweep row's click opens that
run's signals in the runs tab. Written to one file (``live=False``) there is no Python
behind it: every signal of a run is in the file, decimated over the whole run, and the
choice of signals shows and hides them; the sweep's filters work the same in both (they
run in the browser, bokeh's CustomJS)."""
from __future__ import annotations

import base64
import html
import math
from collections import defaultdict
from typing import Callable

import numpy as np
from bokeh.core.validation import silence
from bokeh.core.validation.warnings import EMPTY_LAYOUT
from bokeh.events import RangesUpdate
from bokeh.layouts import column, row
from bokeh.models import (BasicTicker, CDSView, CheckboxGroup, ColorBar, ColumnDataSource, CustomJS, DataTable,
                          Div, IndexFilter, LinearColorMapper, MultiChoice, NumberFormatter, RadioButtonGroup, Range1d,
                          Select, Span, TableColumn, TabPanel, Tabs)
from bokeh.palettes import Category10_10, Viridis256
from bokeh.plotting import figure

from . import decimate
from .results import Comparison, Reproduce, ResultError, Run, Sweep

DASHES = ("solid", "dashed", "dotted", "dotdash", "dashdot")
EVENT_COLORS = {"violation": "red", "safe_mode": "orange", "saturated": "purple"}
PLOT_WIDTH, PLOT_HEIGHT = 900, 260
silence(EMPTY_LAYOUT, True)   # the page's error and plot columns are empty until there is something to show


def escape(text: str) -> str:
    return html.escape(str(text))


def error_div(message: str) -> Div:
    return Div(text=f'<div class="view-error" style="color:#b00;font-weight:bold">{escape(message)}</div>',
               name="error", width=PLOT_WIDTH)


# ---------------------------------------------------------------------- runs
class RunsView:
    """Runs overlaid on one shared time axis: the chosen signals on one plot or stacked,
    the runs' events as vertical lines, their metadata beside."""

    def __init__(self, runs: list[Run], *, live: bool, report: Callable[[str], None], signals: list[str] | None = None):
        self.runs, self.live, self.report = list(runs), live, report
        self.sources: dict[tuple[int, str], ColumnDataSource] = {}
        names = list(dict.fromkeys(n for r in self.runs for n in r.signal_names))
        chosen = [s for s in (signals or []) if s in names] or names[:1]
        self.choice = MultiChoice(title="signals (type to search)", options=names, value=chosen, name="signals",
                                  width=PLOT_WIDTH, search_option_limit=50)
        self.layout = RadioButtonGroup(labels=["one plot", "stacked"], active=0, name="layout",
                                       disabled=not live)
        self.shown = CheckboxGroup(labels=[r.name for r in self.runs], active=list(range(len(self.runs))),
                                   name="runs")
        self.x_range = Range1d(*self._span())
        self.plots = column(name="plots")
        self.errors = column(name="run-errors")
        self.meta = column(*[self._meta(r) for r in self.runs], name="metadata", width=420)
        if live:
            for w, attr in ((self.choice, "value"), (self.layout, "active"), (self.shown, "active")):
                w.on_change(attr, lambda attr, old, new: self.redraw())
        self.redraw()
        if not live:
            self._static_toggle()
        self.panel = row(column(self.choice, row(self.layout, self.shown), self.errors, self.plots), self.meta)

    def add(self, run: Run) -> None:
        """Overlay one more run (a sweep row's)."""
        if any(r.folder == run.folder for r in self.runs):
            return
        self.runs.append(run)
        self.choice.options = list(dict.fromkeys([*self.choice.options, *run.signal_names]))
        self.shown.labels = [*self.shown.labels, run.name]
        self.shown.active = [*self.shown.active, len(self.runs) - 1]
        self.meta.children = [*self.meta.children, self._meta(run)]
        self.x_range.start, self.x_range.end = self._span()
        self.redraw()

    def _span(self) -> tuple[float, float]:
        ends = [(float(r.time[0]), float(r.time[-1])) for r in self.runs]
        return (min(e[0] for e in ends), max(e[1] for e in ends)) if ends else (0.0, 1.0)

    def _meta(self, run: Run) -> Div:
        rows = "".join(f"<tr><td><b>{escape(k)}</b></td><td>{escape(v)}</td></tr>" for k, v in run.summary().items())
        events = run.events()
        listed = "".join(f"<li>{e.time:.3f} s: {escape(e.kind)} {escape(e.detail)}</li>" for e in events[:50])
        more = f"<li>... {len(events) - 50} more</li>" if len(events) > 50 else ""
        return Div(text=f"<h3>{escape(run.name)}</h3><p>{escape(run.folder)}</p><table>{rows}</table>"
                        f"<h4>events ({len(events)})</h4><ul>{listed}{more}</ul>", width=420, name=f"meta:{run.name}")

    def _line_data(self, k: int, signal: str, start=None, end=None) -> dict:
        run = self.runs[k]
        t, y = decimate.min_max(run.time, run.signals([signal])[signal], start, end)
        return {"time": t, "value": y}

    def _source(self, k: int, signal: str) -> ColumnDataSource | None:
        if signal not in self.runs[k].signal_names:
            return None
        if (k, signal) not in self.sources:
            self.sources[(k, signal)] = ColumnDataSource(self._line_data(k, signal, self.x_range.start,
                                                                          self.x_range.end))
        return self.sources[(k, signal)]

    def _figure(self, title: str, name: str):
        f = figure(title=title, name=name, x_range=self.x_range, width=PLOT_WIDTH, height=PLOT_HEIGHT,
                   x_axis_label="time (s)", tools="xpan,xwheel_zoom,box_zoom,reset,save,hover",
                   tooltips=[("t", "@time{0.000}"), ("value", "@value")])
        for k in self.shown.active:
            for e in self.runs[k].events():
                f.add_layout(Span(location=e.time, dimension="height", line_dash=DASHES[k % len(DASHES)],
                                  line_color=EVENT_COLORS.get(e.kind.split(" ")[0], "gray"), line_width=1.5))
        if self.live:
            f.on_event(RangesUpdate, self._zoomed)
        return f

    def _lines(self, f, signals: list[str], runs: list[int], *, all_visible=True) -> None:
        options = list(self.choice.options)
        for s in signals:
            for k in runs:
                try:
                    src = self._source(k, s)
                except ResultError as e:
                    self._error(str(e))
                    continue
                if src is None:
                    continue
                label = f"{self.runs[k].name}: {s}" if len(self.runs) > 1 else s
                f.line("time", "value", source=src, legend_label=label, name=f"line:{k}:{s}",
                       line_color=Category10_10[options.index(s) % 10], line_dash=DASHES[k % len(DASHES)], line_width=1.5,
                       visible=all_visible or s in self.choice.value)
        f.y_range.only_visible = True   # the y axis fits the lines shown
        if f.legend:
            for item in f.legend.items:
                item.visible = all(r.visible for r in item.renderers)
            f.legend.click_policy = "hide"
            f.legend.location = "top_left"

    def redraw(self) -> None:
        self.errors.children = []
        chosen, runs = list(self.choice.value), sorted(self.shown.active)
        every = chosen if self.live else list(self.choice.options)
        for k in runs:   # one pass over each run's file for every column the plots need
            try:
                self.runs[k].signals([s for s in every if s in self.runs[k].signal_names])
            except ResultError as e:
                self._error(str(e))
        if self.layout.active == 0 or not self.live:
            f = self._figure(", ".join(chosen)[:120] or "no signal chosen", "plot:one")
            self._lines(f, every, runs, all_visible=self.live)
            self.plots.children = [f]
        else:
            figs = []
            for s in chosen:
                f = self._figure(s, f"plot:{s}")
                self._lines(f, [s], runs)
                figs.append(f)
            self.plots.children = figs

    def _static_toggle(self) -> None:
        """No server: the choice of signals shows and hides the lines the file holds."""
        lines = [r for f in self.plots.children for r in f.renderers if (r.name or "").startswith("line:")]
        f = self.plots.children[0]
        toggle = CustomJS(args={"lines": lines, "plot": f, "legend": f.legend[0], "choice": self.choice,
                                "shown": self.shown}, code="""
            const chosen = new Set(choice.value), runs = new Set(shown.active.map(String));
            for (const r of lines) {   // a line's name is line:RUN:SIGNAL
                const [, run, ...signal] = r.name.split(':');
                r.visible = runs.has(run) && chosen.has(signal.join(':'));
            }
            for (const item of legend.items) item.visible = item.renderers.some(r => r.visible);
            plot.title.text = choice.value.join(', ').slice(0, 120) || 'no signal chosen';
        """)
        self.choice.js_on_change("value", toggle)
        self.shown.js_on_change("active", toggle)

    def _zoomed(self, event) -> None:
        for (k, s), src in self.sources.items():
            src.data = self._line_data(k, s, event.x0, event.x1)

    def _error(self, message: str) -> None:
        self.report(message)
        self.errors.children = [*self.errors.children, error_div(message)]


# ---------------------------------------------------------------------- a sweep
def _text(v) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return "" if v is None else str(v)


class SweepView:
    """The table with a filter per axis and on the status, a metric against one or two
    axes, and (served) a row's click to its run's signals."""

    def __init__(self, sweep: Sweep, *, live: bool, open_run: Callable[[Sweep, int], None] | None):
        self.sweep, self.live = sweep, live
        filtered = [*sweep.labels, "status"]
        data = {n: [r.get(n) for r in sweep.rows] for n in ["run", *sweep.labels, "status", "error"]}
        data["error"] = [e or "" for e in data["error"]]
        data.update({n: [math.nan if r.get(n) is None else r[n] for r in sweep.rows] for n in sweep.metrics})
        for n in filtered:
            data[f"text:{n}"] = [_text(r.get(n)) for r in sweep.rows]
        self.source = ColumnDataSource(data, name=f"sweep-source:{sweep.name}")
        self.view = CDSView(filter=IndexFilter(list(range(len(sweep.rows)))))
        number = NumberFormatter(format="0.[000000]")
        columns = [TableColumn(field="run", title="run", width=50)]
        columns += [TableColumn(field=n, title=n) for n in sweep.labels]
        columns += [TableColumn(field="status", title="status", width=60)]
        metrics = sorted(sweep.metrics, key=lambda m: not m.startswith("mean."))  # the means first
        columns += [TableColumn(field=n, title=n, formatter=number, width=130) for n in metrics]
        columns += [TableColumn(field="error", title="error", width=300)]
        self.table = DataTable(source=self.source, view=self.view, columns=columns, width=1300, height=300,
                               name=f"sweep-table:{sweep.name}", selectable=True, index_position=None,
                               autosize_mode="none")
        self.count = Div(text=f"{len(sweep.rows)} of {len(sweep.rows)} runs shown", name=f"sweep-count:{sweep.name}")
        self.filters = [MultiChoice(title=n, options=sorted(set(data[f"text:{n}"]), key=_order), value=[],
                                    name=f"filter:{n}", width=220) for n in filtered]
        apply = CustomJS(args={"source": self.source, "view": self.view, "filters": self.filters,
                               "fields": [f"text:{n}" for n in filtered], "count": self.count,
                               "total": len(sweep.rows)}, code="""
            const n = source.get_length();
            const keep = [];
            for (let i = 0; i < n; i++) {
                let ok = true;
                for (let j = 0; j < filters.length && ok; j++) {
                    const want = filters[j].value;
                    ok = want.length == 0 || want.includes(source.data[fields[j]][i]);
                }
                if (ok) keep.push(i);
            }
            view.filter.indices = keep;
            count.text = `${keep.length} of ${total} runs shown`;
        """)
        for f in self.filters:
            f.js_on_change("value", apply)
        axes = sweep.labels   # an axis of strings (scenario names) plots as categories
        # written to a file, the plot is the one drawn then: its choices need the server
        self.metric = Select(title="metric", options=sweep.metrics, value=_default_metric(sweep.metrics),
                             name="sweep-metric", disabled=not live)
        self.x_axis = Select(title="against", options=axes, value=axes[0] if axes else "",
                             name="sweep-x", disabled=not live)
        self.y_axis = Select(title="and (heatmap)", options=["none", *axes], value="none", name="sweep-y",
                             disabled=not live)
        self.plot = column(self._plot(), name="sweep-plot")
        hint = ("click a row to see its run's signals" if live and sweep.kept else
                "the sweep kept no run's signals (record = true in its file keeps them)" if not sweep.kept else
                "a row's run opens in the served page (exo-cosim view)")
        if live:
            for w in (self.metric, self.x_axis, self.y_axis):
                w.on_change("value", lambda attr, old, new: self.redraw())
            self.view.filter.on_change("indices", lambda attr, old, new: self.redraw())
            if open_run is not None:
                self.source.selected.on_change("indices", lambda attr, old, new: self._clicked(new, open_run))
        self.panel = column(Div(text=f"<h2>sweep {escape(sweep.name)}</h2><p>{escape(sweep.folder)}; "
                                     f"{len(sweep.kept)} runs kept; {escape(hint)}</p>"),
                            row(*self.filters), self.count, self.table,
                            row(self.metric, self.x_axis, self.y_axis), self.plot)

    def _rows(self) -> list[dict]:
        return [self.sweep.rows[i] for i in self.view.filter.indices]

    def redraw(self) -> None:
        self.plot.children = [self._plot()]

    def _plot(self):
        metric, x, y = self.metric.value, self.x_axis.value, self.y_axis.value
        rows = [r for r in self._rows() if r.get("status") == "ok" and isinstance(r.get(metric), float)]
        if not metric or not x:
            return Div(text="no metric or no axis to plot")
        if y == "none" or y == x:
            groups = defaultdict(list)
            for r in rows:
                groups[r[x]].append(r[metric])
            xs = sorted(groups, key=_order)
            categorical = any(isinstance(v, str) for v in xs)
            ranges = {"x_range": [str(v) for v in xs]} if categorical else {}
            f = figure(title=f"{metric} against {x}", name="sweep-line", width=PLOT_WIDTH, height=320,
                       x_axis_label=x, y_axis_label=metric, **ranges)
            key = (lambda v: str(v)) if categorical else (lambda v: v)
            f.scatter([key(r[x]) for r in rows], [r[metric] for r in rows], size=5, alpha=0.4, legend_label="runs")
            f.line([key(v) for v in xs], [float(np.mean(groups[v])) for v in xs], line_width=2, legend_label="mean")
            return f
        cells = defaultdict(list)
        for r in rows:
            cells[(str(r[x]), str(r[y]))].append(r[metric])
        xs = [str(v) for v in sorted({r[x] for r in rows}, key=_order)]
        ys = [str(v) for v in sorted({r[y] for r in rows}, key=_order)]
        means = {c: float(np.mean(v)) for c, v in cells.items()}
        mapper = LinearColorMapper(palette=Viridis256, low=min(means.values(), default=0),
                                   high=max(means.values(), default=1))
        f = figure(title=f"{metric} against {x} and {y} (mean per cell)", name="sweep-heatmap", width=PLOT_WIDTH,
                   height=420, x_range=xs, y_range=ys, x_axis_label=x, y_axis_label=y,
                   tooltips=[(x, "@x"), (y, "@y"), (metric, "@value")])
        src = ColumnDataSource({"x": [c[0] for c in means], "y": [c[1] for c in means], "value": list(means.values())})
        f.rect("x", "y", 1, 1, source=src, fill_color={"field": "value", "transform": mapper}, line_color=None)
        f.add_layout(ColorBar(color_mapper=mapper, ticker=BasicTicker()), "right")
        return f

    def _clicked(self, indices: list[int], open_run) -> None:
        for i in indices:
            index = self.sweep.rows[i]["run"]
            if index in self.sweep.kept:
                open_run(self.sweep, index)


def _order(v):
    return (0, v, "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0, str(v))


def _default_metric(metrics: list[str]) -> str:
    return next((m for m in metrics if m.startswith("mean.")), metrics[0] if metrics else "")


# ---------------------------------------------------------------------- reproduce
def reproduce_panel(rep: Reproduce):
    parts = [Div(text=f"<h2>reproduce</h2><p>{escape(rep.folder)}</p>")]
    for k, table in enumerate(rep.tables):
        parts += [Div(text=f"<h3>{escape(table.title)}</h3>"), _comparison_table(table, f"reproduce-table:{k}")]
    for caption, png in rep.figures:
        data = base64.b64encode(png.read_bytes()).decode()
        parts.append(Div(text=f'<figure><img src="data:image/png;base64,{data}" style="max-width:900px">'
                              f"<figcaption>{escape(caption)} ({escape(png.name)})</figcaption></figure>",
                         name=f"figure:{png.name}"))
    return column(*parts)


def _comparison_table(table: Comparison, name: str) -> DataTable:
    fields = [f"c{k}" for k in range(len(table.columns))]
    data = {f: [(math.nan if v is None else v) if not isinstance(v, str) else v for v in col]
            for f, col in zip(fields, zip(*table.rows))} if table.rows else {f: [] for f in fields}
    number = NumberFormatter(format="0.[0000]")
    columns = [TableColumn(field=f, title=t, formatter=number) if any(isinstance(v, float) for v in data[f])
               else TableColumn(field=f, title=t) for f, t in zip(fields, table.columns)]
    return DataTable(source=ColumnDataSource(data), columns=columns, width=1300, height=28 * len(table.rows) + 40,
                     name=name, index_position=None)


# ---------------------------------------------------------------------- the page
def build(doc, results: list, *, live: bool, report: Callable[[str], None], signals: list[str] | None = None):
    """Fill `doc` with the page of `results` (path -> a result or a ResultError)."""
    runs = [r for r in results if isinstance(r, Run)]
    errors = [error_div(str(e)) for e in results if isinstance(e, ResultError)]
    tabs: list[TabPanel] = []
    runs_view = None

    def open_run(sweep: Sweep, index: int) -> None:
        nonlocal runs_view
        try:
            run = sweep.run(index)
            if runs_view is None:
                runs_view = RunsView([run], live=live, report=report, signals=signals)
                tab_list.tabs = [TabPanel(child=runs_view.panel, title="runs"), *tab_list.tabs]
            else:
                runs_view.add(run)
            tab_list.active = 0
        except ResultError as e:
            report(str(e))
            page.children = [*page.children, error_div(str(e))]

    if runs:
        try:
            runs_view = RunsView(runs, live=live, report=report, signals=signals)
            tabs.append(TabPanel(child=runs_view.panel, title="runs"))
        except ResultError as e:
            report(str(e))
            errors.append(error_div(str(e)))
    for r in results:
        if isinstance(r, Sweep):
            tabs.append(TabPanel(child=SweepView(r, live=live, open_run=open_run).panel, title=f"sweep {r.name}"))
        elif isinstance(r, Reproduce):
            tabs.append(TabPanel(child=reproduce_panel(r), title="reproduce"))
    tab_list = Tabs(tabs=tabs, name="tabs")
    page = column(Div(text="<h1>exo-cosim view</h1>"), *errors, tab_list, name="page")
    doc.add_root(page)
    doc.title = "exo-cosim view"
