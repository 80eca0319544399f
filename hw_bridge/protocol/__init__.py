"""What goes on the wire and what it means: ``config`` (the scenario's ``can`` table),
``pdo`` (the PDO layout and the CiA 402 objects), ``busload`` (the bus budget),
``scaling`` (counts, per-mille and DBC counts to SI units and back) and ``transport``
(python-can buses, and the echo filter udp_multicast needs)."""
