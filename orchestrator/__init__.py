"""Co-simulation of dual-arm rehabilitation exoskeletons with humans in the loop.

- ``orchestrator.cosim``: the engine, which knows nothing of exoskeletons (components,
  FMU backend, registries, graph, master, observers, scenarios, results, SSP);
- ``orchestrator.experiments``: the papers' experiments (subjects and roles, metrics,
  figures, reproduce, the report), an extension of the engine;
- ``orchestrator.cli``: the command line, composed of the engine's and the plug-ins'
  subcommands. The CAN bridge to real hardware is the separate package ``hw_bridge``.
"""
