"""``exo-cosim view``: runs, sweeps and the reproduce reports in a browser (bokeh).

Layers, bottom up: ``results`` (the one reader of the result files: a new format changes
it alone), ``decimate`` (min/max per pixel bucket, for the screen), ``page`` (the bokeh
Document: runs, sweeps, reproduce) and ``commands`` (the subcommand: a bokeh server on
127.0.0.1, or ``--static`` one HTML file). It imports the engine's public names and the
sweep's table reader (``orchestrator.sweep.table``), and nothing imports it: the CLI finds
its command by entry point.
"""
