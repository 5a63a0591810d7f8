"""The source a stage's output depends on: its module and every project module it imports.

A cached output is served only while this hash is unchanged, so an edit to a shared module
(``stages/gps.py`` under ingest, ``stages/geometry.py`` under sfm and fuse) re-runs every stage that
imports it, directly or through another module. The imports are found by the standard library's
:class:`modulefinder.ModuleFinder`, kept to the project's own packages: third-party packages are
not descended into (their versions are part of the fingerprint instead).
"""
from __future__ import annotations

import functools
import hashlib
import inspect
import modulefinder
from pathlib import Path
from typing import Callable

PROJECT_ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stages", "pipeline")


class _ProjectFinder(modulefinder.ModuleFinder):
    def find_module(self, name, path, parent=None):
        top = parent.__name__.partition(".")[0] if parent else name
        if top not in PACKAGES and name != "__init__":  # a package's own __init__ is looked up alone
            raise ImportError(name)  # recorded as not found, never read
        return super().find_module(name, path, parent)


@functools.cache  # which modules a stage imports is fixed for a process; their bytes are read each time
def project_modules(source: Path) -> list[Path]:
    """The files of ``source`` and of every project module it imports, transitively (imports
    inside functions included), sorted."""
    finder = _ProjectFinder(path=[str(PROJECT_ROOT)])
    finder.run_script(str(source))
    files = {Path(m.__file__).resolve() for m in finder.modules.values() if m.__file__}
    return sorted(f / "__init__.py" if f.is_dir() else f for f in files)  # a package is its __init__


def source_hash(stage_run: Callable) -> str:
    """sha256 over the path and bytes of every project module behind a stage's ``run``."""
    digest = hashlib.sha256()
    for path in project_modules(Path(inspect.getsourcefile(stage_run)).resolve()):
        digest.update(str(path.relative_to(PROJECT_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()
