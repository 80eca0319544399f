"""hw_bridge: the arm FMU swapped for a CANopen (CiA 402) bridge to the real arm.

Layers, bottom up: ``config`` (the scenario's ``can`` table), ``pdo`` / ``busload`` /
``scaling`` / ``kinematics`` (what goes on the wire and what it means), ``safety`` (the
supervisor), ``rt`` (pacing), ``bridge`` (the component the master steps), ``sim`` (the
simulated exoskeleton for tests and ``--simulate``), ``hil`` (running a scenario), and
``netns`` (a private network namespace for udp_multicast across processes).
"""
