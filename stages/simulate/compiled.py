"""The control step's arithmetic, compiled (numba).

A control step of one car did some 150 numpy operations on arrays of one entry, each costing a
microsecond of dispatch for nanoseconds of arithmetic: two thirds of a rollout's time against the
physics' third. The functions of the step loop over the vehicles (one array entry a vehicle) and
do each vehicle's arithmetic on floats: numba compiles such loops in a tenth of the time it takes
over the same lines as whole-array expressions (3 s for the step against 15). Without
``fastmath`` the compiled code does the same IEEE operations in the same order as numpy did, and
its transcendental functions are libm's, which numpy's are on this machine's SIMD level: the
simulation is the same to the bit (measured: every output array of the stress cases' optimised
runs, of street scenes of 1 and 10 cars and of the sample clips' true inputs and crash scenes
hashed the same before and after). ``error_model="numpy"``: a division by zero gives inf or NaN,
as numpy does, instead of raising.

Compiled code is cached on disk (beside the module in ``__pycache__``, else in the user's cache;
with neither writable, each process compiles), so a function is compiled once per version of the
code. Numba stamps a cached function with its own file alone, but a compiled function inlines the
compiled functions and the constants it takes from other modules (``servo`` calls
``actuation``'s, ``fleet`` reads ``vehicle``'s): the stamp here is the hash of every module of
this package instead, so an edit anywhere in it compiles afresh rather than serving stale machine
code.
"""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numba
from numba.core.caching import CompileResultCacheImpl, FunctionCache, InTreeCacheLocator, UserWideCacheLocator

PACKAGE_DIR = Path(__file__).resolve().parent


def source_tree_stamp(directory: Path) -> str:
    """sha256 over the name and bytes of every Python module in ``directory``."""
    digest = hashlib.sha256()
    for path in sorted(directory.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache  # the package's sources are fixed for a process (as its imported modules are)
def package_stamp() -> str:
    return source_tree_stamp(PACKAGE_DIR)


class _PackageStamped:
    def get_source_stamp(self) -> str:
        return package_stamp()


class _InTreeLocator(_PackageStamped, InTreeCacheLocator):
    pass


class _UserWideLocator(_PackageStamped, UserWideCacheLocator):
    pass


class _PackageCacheImpl(CompileResultCacheImpl):
    _locator_classes = [_InTreeLocator, _UserWideLocator]


class _PackageCache(FunctionCache):
    _impl_class = _PackageCacheImpl


def compiled(fn):
    """Decorator: compile a function of numpy arrays and floats (called from Python or from
    compiled code), cached under the package's stamp."""
    dispatcher = numba.njit(nogil=True, error_model="numpy")(fn)
    try:
        dispatcher._cache = _PackageCache(fn)  # what ``cache=True`` does, with the package's stamp
    except RuntimeError:  # no writable cache directory (a read-only install): compile in each process
        pass
    return dispatcher
