"""The simulated exoskeleton, for the tests and ``hil --simulate``: ``drive`` (a CiA 402
drive as a canopen ``LocalNode``), ``exoskeleton`` (drives, force sensor and the FMU
physics on one bus), ``faults`` (what can be injected, on either side of the bus) and
``process`` (a simulated exoskeleton in a child process, both sides)."""
