"""Command line: PYTHONPATH=fmus/common python -m fmugen ...

    python -m fmugen variants TABLE                      # print the variant names
    python -m fmugen generate TABLE VARIANT OUTDIR       # model_vars.h, modelDescription.xml, index.html
    python -m fmugen package TABLE VARIANT GENDIR BINARIES OUT [FMI_VERSION]
                          # zip everything into OUT.fmu; BINARIES: PLATFORM=PATH,... (linux64, win64);
                          # FMI_VERSION 2 (default) or 3
    python -m fmugen ports-doc [--check] DOC            # DOC's port tables (ports_doc.py)
"""
from __future__ import annotations

import sys

from . import ports_doc
from .package import generate, package
from .table import TableError, variant_names


def main(argv: list[str]) -> int:
    try:
        if len(argv) == 2 and argv[0] == "variants":
            print(" ".join(variant_names(argv[1])))
        elif len(argv) == 4 and argv[0] == "generate":
            generate(*argv[1:])
        elif len(argv) in (6, 7) and argv[0] == "package":
            package(*argv[1:])
        elif argv and argv[0] == "ports-doc":
            return ports_doc.main(argv[1:])
        else:
            print(__doc__, file=sys.stderr)
            return 2
    except TableError as e:
        print(f"fmugen: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
