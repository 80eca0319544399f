"""The bridge at run time: ``drive`` (set-up and arming of one CiA 402 node), ``cycle``
(one bus's phase-locked SYNC/RPDO/TPDO cycle), ``safety`` (the supervisor and its
watchdogs), ``kinematics`` (x and xd from the measured joints), ``rt`` (pacing and the
run's real-time set-up), ``stop`` (the safe stop: torque to zero, the drives disabled or
handed over to their heartbeat consumers, for one arm and for several together, and the
roll-back of a failed arming), ``bridge`` (``CanArm``, the component the engine steps)
and ``observers`` (arming and the safe stop, as observers of the engine's runner)."""
