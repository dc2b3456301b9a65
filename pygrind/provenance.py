"""Which code produced a run: the version a run folder's summary.json records as ``"code"``.

``code_version()`` gives

* ``pygrind``: the package version;
* ``run_code``: a SHA-256 (first 16 hex digits) over the source files that decide what a run folder
  holds - the condition and its derived quantities, the drum geometry and meshes, the deck writer and
  its templates, the runner and results, the collision-energy extraction and the contact law
  (:data:`RUN_CODE`).  Analysis code (breakage, kinetics, scale-up) is not in it: it is applied again
  to the stored energies whenever a table is made.  Docs, tests and commits that leave these files
  alone keep the fingerprint, so points run at different commits of the same run code compare;
* ``git``: the commit of the checkout pygrind was imported from, when it is one (else None), with
  ``git_dirty`` when the run-code files differ from that commit.

The run code is per engine: what every run shares (:data:`SHARED_CODE`) plus the LIGGGHTS adapter
or the numpy DEM (:data:`ENGINE_CODE`), so work on one engine leaves the other's fingerprint alone.

``pygrind scaleup`` refuses a table whose points carry different ``run_code`` fingerprints (or none).
"""
from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

from ._version import __version__

PACKAGE = Path(__file__).resolve().parent
#: files and folders (relative to the package) whose content decides any run folder's results
SHARED_CODE = ("config.py", "quantities.py", "geometry.py", "contact_law.py", "energy", "data")
#: and those of each engine's runs
ENGINE_CODE = {"liggghts": ("engine",),
               "refdem": ("refdem/engine.py", "refdem/walls.py", "refdem/contact.py", "refdem/energy.py",
                          "refdem/run.py")}


def run_code(engine: str) -> tuple[str, ...]:
    """The run-code files and folders of engine ("liggghts" or "refdem")."""
    return SHARED_CODE + ENGINE_CODE[engine]


def _run_code_files(engine: str) -> list[Path]:
    out = []
    for rel in run_code(engine):
        p = PACKAGE / rel
        if p.is_dir():
            out += [f for f in p.rglob("*") if f.is_file() and "__pycache__" not in f.parts
                    and f.suffix != ".pyc"]
        elif p.is_file():
            out.append(p)
    return sorted(out)


@functools.lru_cache(maxsize=None)
def run_code_fingerprint(engine: str = "liggghts") -> str:
    """SHA-256 (16 hex digits) over the relative paths and bytes of engine's run-code files."""
    h = hashlib.sha256()
    for f in _run_code_files(engine):
        h.update(f.relative_to(PACKAGE).as_posix().encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(PACKAGE), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


@functools.lru_cache(maxsize=None)
def code_version(engine: str = "liggghts") -> dict:
    """{"pygrind", "engine", "run_code", "git", "git_dirty"} of the imported package for a run of
    engine (JSON-ready)."""
    commit = _git("rev-parse", "HEAD")
    dirty = None
    if commit:
        st = _git("status", "--porcelain", "--", *run_code(engine))
        dirty = bool(st) if st is not None else None
    return {"pygrind": __version__, "engine": engine, "run_code": run_code_fingerprint(engine),
            "git": commit, "git_dirty": dirty}
