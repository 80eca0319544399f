#!/usr/bin/env python3
"""Write paper B's plant files (the command of the package tools/paperb_plant).

    .venv/bin/python tools/paperB_plant.py            # write the URDFs, exo_dual's q0 and the subjects file
    .venv/bin/python tools/paperB_plant.py --check    # exit 1 if a written file is stale
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))         # the package beside this command
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))  # and the orchestrator, from a checkout
from paperb_plant import write  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Write paper B's plant: the URDFs, exo_dual's default q0 and the "
                                     "subjects file, from the subjects' height and weight.")
    parser.add_argument("--check", action="store_true", help="exit 1 if a written file is stale")
    sys.exit(write(parser.parse_args().check))
