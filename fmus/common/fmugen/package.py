"""Write the generated files of one variant, and zip a built binary with them into an .fmu."""
from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from .render import render_documentation, render_header, render_model_description, source_files
from .table import load_model


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def generate(table: str, variant: str, outdir: str) -> None:
    """OUTDIR/model_vars.h, OUTDIR/modelDescription.xml and OUTDIR/documentation/index.html."""
    model = load_model(table, variant)
    out = Path(outdir)
    write_atomic(out / "model_vars.h", render_header(model))
    write_atomic(out / "modelDescription.xml", render_model_description(model))
    write_atomic(out / "documentation" / "index.html", render_documentation(model))


def package(table: str, variant: str, gendir: str, shared_object: str, out_fmu: str) -> None:
    """Zip the generated files, the binary, the sources and resources/ into OUT_FMU."""
    model = load_model(table, variant)
    gen = Path(gendir)
    out = Path(out_fmu)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".zip")
    os.close(fd)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(gen / "modelDescription.xml", "modelDescription.xml")
        zf.write(shared_object, f"binaries/linux64/{variant}.so")
        zf.write(gen / "documentation" / "index.html", "documentation/index.html")
        zf.write(gen / "model_vars.h", "sources/model_vars.h")
        for src in source_files(model):
            zf.write(src, f"sources/{src.name}")
        resources = model.fmu_dir / "resources"
        if resources.is_dir():
            for p in sorted(resources.rglob("*")):
                if p.is_file():
                    zf.write(p, f"resources/{p.relative_to(resources)}")
    shutil.move(tmp, out)
