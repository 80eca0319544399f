"""Every file hw_bridge reads, loaded in one place: the drives' EDS (canopen), the
force sensor's DBC (cantools), an arm FMU's declared ports (the engine's
``declared_ports``), and the JSON a simulated exoskeleton in a child process exchanges
with its parent. Descriptions that cannot change during a run are read once. Writing goes through the engine's
``write_json`` (atomic)."""
from __future__ import annotations

import functools
import json
from pathlib import Path

import canopen

from orchestrator.cosim import PortInfo, declared_ports

DATA = Path(__file__).resolve().parent / "data"
DRIVE_EDS = DATA / "exo_drive.eds"
SENSOR_DBC = DATA / "ft_sensor.dbc"


def drive_dictionary(node_id: int | None = None) -> canopen.ObjectDictionary:
    """The drives' object dictionary (``data/exo_drive.eds``), with ``$NODEID`` resolved
    for `node_id`. A fresh one per call: each canopen node owns its dictionary."""
    return canopen.import_od(str(DRIVE_EDS), node_id)


@functools.lru_cache(maxsize=None)
def sensor_frame(dbc: Path, frame: str):
    """The cantools message `frame` of the DBC file `dbc`.

    Raises
    ------
    KeyError
        `frame` is not a frame of the file.
    Exception
        cantools' own parse errors, for a file it cannot read.
    """
    import cantools
    return cantools.database.load_file(str(dbc)).get_message_by_name(frame)


def fmu_ports(fmu: Path) -> dict[str, PortInfo]:
    """Every variable of the FMU `fmu` as a port (name -> PortInfo), from its model
    description alone: nothing is instantiated (the engine's ``declared_ports``, read
    once per file)."""
    return dict(declared_ports(fmu))


def read_json(path: Path):
    """A JSON file (a child's spec or report)."""
    return json.loads(Path(path).read_text())

