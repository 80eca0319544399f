"""A private network namespace for udp_multicast buses across processes.

udp_multicast works across processes here only inside a namespace of its own
(docs/hardware.md): ``unshare -n``, then ``lo`` up with multicast on and a route for
224.0.0.0/4 via lo. Nothing is ever sent in the default namespace.
"""
from __future__ import annotations

import shlex
import shutil
import subprocess

SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


def available() -> str | None:
    """None if a private namespace can be made here, else the reason."""
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True, text=True)
    if probe.returncode:
        return f"cannot create a private network namespace: {probe.stderr.strip()}"
    return None


def command(argv: list[str]) -> list[str]:
    """`argv` run inside a fresh private network namespace with multicast on lo."""
    return ["unshare", "-n", "sh", "-c", f"{SETUP} && exec {shlex.join(argv)}"]
