"""hw_bridge: the arm FMU swapped for a CANopen (CiA 402) bridge to the real arm, as a
plug-in of the co-simulation engine (it uses only ``orchestrator.cosim``'s public names).

Layers, bottom up:

- ``files`` (every file it reads: EDS, DBC, an FMU's model description, JSON) and
  ``data/`` (the drives' EDS, the force sensor's DBC);
- ``protocol``: ``config`` (the scenario's ``can`` table), ``pdo``, ``busload``,
  ``scaling``, ``transport`` (what goes on the wire and what it means);
- ``runtime``: ``drive`` (one CiA 402 node's set-up and arming), ``cycle`` (one bus's
  cycle), ``safety`` (the supervisor and its watchdogs), ``kinematics``, ``rt``
  (pacing), ``stop`` (the safe stop of one arm and of several together), ``bridge``
  (``CanArm``, the component the engine steps), ``observers`` (arming and the safe
  stop in the engine's runner);
- ``sim``: the simulated exoskeleton (``drive``, ``exoskeleton``, ``faults``,
  ``process`` for a child process, ``devices`` for a run's set of them);
- ``hil`` (the scenario's split and the HIL run on the engine's pipeline), ``plugin``
  (the ``can`` backend and the ``hil`` command the engine finds by entry point), and
  ``netns`` (a private network namespace for udp_multicast across processes).
"""
import logging

# A library's logger: nothing reaches stderr unless the application configures logging
# (the supervisor's events are in events.json; the hil command prints its report).
logging.getLogger(__name__).addHandler(logging.NullHandler())
