#!/usr/bin/env python3
"""Source hygiene, run first by `make test`: no tabs or trailing whitespace, a final
newline, and ASCII only in C sources (FMU sources are compiled by other people's
toolchains)."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHECKED = (".c", ".h", ".py", ".toml", ".urdf", ".html", ".md", ".cfg", ".txt", "")
ASCII_ONLY = (".c", ".h")


def tracked_files():
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:  # not a checkout: everything below the root
        return [p for p in ROOT.rglob("*") if p.is_file() and ".venv" not in p.parts and "build" not in p.parts]
    return [ROOT / line for line in out.stdout.splitlines() if line]


def main() -> int:
    problems = []
    for path in tracked_files():
        if not path.is_file() or path.suffix not in CHECKED or (path.suffix == "" and path.name != "Makefile"):
            continue
        data = path.read_bytes()
        rel = path.relative_to(ROOT)
        if path.suffix in ASCII_ONLY:
            for lineno, line in enumerate(data.split(b"\n"), 1):
                if any(b > 127 for b in line):
                    problems.append(f"{rel}:{lineno}: non-ASCII character in a C source")
        text = data.decode("utf-8", "replace")
        for lineno, line in enumerate(text.split("\n"), 1):
            if line.rstrip() != line:
                problems.append(f"{rel}:{lineno}: trailing whitespace")
            if "\t" in line and path.name != "Makefile":
                problems.append(f"{rel}:{lineno}: tab character")
        if data and not data.endswith(b"\n"):
            problems.append(f"{rel}: no newline at end of file")
    for p in problems:
        print(p)
    print(f"lint: {len(problems)} problem(s)" if problems else "lint: clean")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
