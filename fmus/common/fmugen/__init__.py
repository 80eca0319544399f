"""Generate an FMU's modelDescription.xml, C variable header and documentation from
its variable table, and package the built binary into an .fmu archive.

The variable table (``fmus/<name>/variables.toml``) is the single source of an FMU's
interface: the XML, the value-reference enum, the named-value constants, the C struct
of values and the start values all come from it, so they cannot drift apart.

    table.py    load and validate a table: Model, Variable, TableError
    render.py   modelDescription.xml, model_vars.h, documentation/index.html
    package.py  write the generated files; zip them with the binary into an .fmu
    ports_doc.py the port tables of docs/ports.md (``python -m fmugen ports-doc``)
    __main__.py the command line (``python -m fmugen``, with fmus/common on PYTHONPATH)
"""
from .package import generate, package, write_atomic
from .render import (_c_number, _xml_number, render_documentation, render_header,
                     render_model_description, source_c_files, source_files)
from .table import (STRING_CAPACITY, TYPES, UNITS, Model, TableError, Variable, load_model,
                    read_table, variant_names)

__all__ = ["Model", "STRING_CAPACITY", "TYPES", "TableError", "UNITS", "Variable", "generate",
           "load_model", "package", "read_table", "render_documentation", "render_header",
           "render_model_description", "source_c_files", "source_files", "variant_names",
           "write_atomic", "_c_number", "_xml_number"]
