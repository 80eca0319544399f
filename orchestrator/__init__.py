"""Co-simulation orchestrator for the dual-arm exoskeleton component set.

Layers, bottom up: ``component`` (the interface every backend satisfies),
``fmu_backend`` (FMUs through fmpy), ``simulate`` (running one component on
input profiles), ``recorder`` (atomic CSV and metadata) and ``cli``.
"""
