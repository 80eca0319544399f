"""Write the generated files of one variant, and zip a built binary with them into an .fmu."""
from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from . import fmi3
from .render import (LOG_CATEGORIES, render_documentation, render_header, render_model_description,
                     source_c_files, source_files)
from .table import TableError, load_model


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
    sources3 = source_c_files(model) + [FMI3_GLUE.name]
    write_atomic(out / "fmi3" / "modelDescription.xml",
                 fmi3.render_model_description(model, LOG_CATEGORIES))
    write_atomic(out / "fmi3" / "buildDescription.xml", fmi3.render_build_description(model, sources3))


# the FMI 3.0 layer over the FMI 2.0 glue, in its own folder so that FMI 2.0 builds leave it out
FMI3_GLUE = Path(__file__).resolve().parent.parent / "fmi3" / "fmi3_glue.c"
# where each platform's binary goes in an archive, by FMI version
BINARY_DIRS = {("2", "linux64"): "binaries/linux64", ("2", "win64"): "binaries/win64",
               ("3", "linux64"): "binaries/x86_64-linux", ("3", "win64"): "binaries/x86_64-windows"}
BINARY_SUFFIX = {"linux64": ".so", "win64": ".dll"}


def package(table: str, variant: str, gendir: str, binaries: str, out_fmu: str, fmi_version: str = "2") -> None:
    """Zip the generated files, the binaries, the sources and resources/ into OUT_FMU.
    BINARIES: the built libraries, comma-separated, each PLATFORM=PATH (a bare PATH is
    linux64's)."""
    model = load_model(table, variant)
    gen = Path(gendir)
    built = dict(b.split("=", 1) if "=" in b else ("linux64", b) for b in binaries.split(","))
    if fmi_version not in ("2", "3") or set(built) - set(BINARY_SUFFIX):
        raise TableError(f"fmi_version {fmi_version!r} or platforms {sorted(built)} unknown")
    out = Path(out_fmu)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".zip")
    os.close(fd)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        md = gen / "fmi3" / "modelDescription.xml" if fmi_version == "3" else gen / "modelDescription.xml"
        zf.write(md, "modelDescription.xml")
        for platform, path in sorted(built.items()):
            zf.write(path, f"{BINARY_DIRS[fmi_version, platform]}/{variant}{BINARY_SUFFIX[platform]}")
        zf.write(gen / "documentation" / "index.html", "documentation/index.html")
        zf.write(gen / "model_vars.h", "sources/model_vars.h")
        for src in source_files(model) + ([FMI3_GLUE] if fmi_version == "3" else []):
            zf.write(src, f"sources/{src.name}")
        if fmi_version == "3":
            zf.write(gen / "fmi3" / "buildDescription.xml", "sources/buildDescription.xml")
        resources = model.fmu_dir / "resources"
        if resources.is_dir():
            for p in sorted(resources.rglob("*")):
                if p.is_file():
                    zf.write(p, f"resources/{p.relative_to(resources)}")
    shutil.move(tmp, out)
