"""The one numba/NumPy switch of poda_hw, and the only module that imports numba.

- `HAVE_NUMBA`: numba is installed and the environment's PODA_HW_NO_NUMBA is not "1".
- `@jit` / `@jit(inline=True)`: marks a kernel of `poda_hw.compiled`. It stays a plain Python function
  (nothing imports numba) until `compile_kernels()` runs; `inline=True` asks numba to inline it into its
  callers (small helpers: a call passing arrays costs more than their bodies).
- `compiled()`: whether `compile_kernels()` has run in this process.
- `use_numba(name)`: every back-end choice of poda_hw (the solvers', the body kernels') — None (numba
  when `HAVE_NUMBA`), "numba" (refused without it) or "numpy"; compiles the kernels when numba.
- `compile_kernels()`: imports every module of `poda_hw.compiled` (so every kernel is marked), wraps
  each kernel in `numba.njit(nogil=True)`, cached on disk, and puts the dispatcher wherever a module of the
  package held the Python function, so kernels call each other compiled, across modules too; numba's
  typing is set up without its BLAS probe (`_typing_without_blas`: scipy.linalg not imported), numba is
  imported without scipy (`_import_numba`), a cached kernel loads without numba's compiler set-up
  (`_machine_code_cache`), numba's runtime loads its compiled part from the cache (`_runtime`) and
  types arrays without importing numpy.ma (`_typeof_arrays_without_ma`): a later run's first frame pays
  for none of these (issue 18). These use numba internals checked on the
  versions `CHECKED_NUMBA` names; any other version takes numba's public path, with no message.

The on-disk cache. numba checks a cached kernel against its own source file only, not against the
functions it calls from other modules, nor the module constants it froze in (`ik.DAMPING_EPS`): an edit
there would leave stale machine code. So `compile_kernels` points numba's cache (`numba.config.CACHE_DIR`,
read by numba's `UserProvidedCacheLocator` when a dispatcher's cache is made, `_LazyCache`) at
`<base>/poda_hw-<key>`, the key a hash of every `KEYED_SOURCES` file: an edit anywhere in them moves every
kernel to a fresh directory and recompiles it. `<base>` is NUMBA_CACHE_DIR when set, else this package's
__pycache__ (`cache_base`). Directories of older sources are left behind (delete __pycache__ to reclaim them).
When that directory holds no kernel yet, `compile_kernels` says on stderr, if a terminal (`COMPILING`),
that the first calls will compile: a cold start takes tens of seconds, which would otherwise look like a
hang.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import pickle
import pkgutil
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

HAVE_NUMBA = os.environ.get("PODA_HW_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None

_PACKAGE = Path(__file__).resolve().parent
#: the sources a compiled kernel depends on: this package, and `limb/ik.py` whose constants kernels read
KEYED_SOURCES = tuple(sorted(_PACKAGE.glob("*.py"))) + (_PACKAGE.parent / "limb" / "ik.py",)

#: the line on stderr, when it is a terminal, if the kernels' cache directory is empty (the first run
#: after an install or an edit of a KEYED_SOURCES file): numba then compiles each kernel at its first
#: call. Not to a pipe or a file: a program reading poda's stderr gets its one-line errors only
COMPILING = ("poda_hw: compiling the numba kernels for these sources, once (30-60 s; cached in {directory}; "
             "`poda warm` does it ahead)")
F = TypeVar("F", bound=Callable[..., Any])
_marked: list[tuple[Callable[..., Any], bool]] = []     # (kernel, inline), in definition order
_compiled = False


def jit(fn: F | None = None, *, inline: bool = False) -> Any:
    """Mark `fn` as a numba kernel (see module doc); usable bare or as `@jit(inline=True)`."""
    def mark(f: F) -> F:
        _marked.append((f, inline))
        return f
    return mark if fn is None else mark(fn)


def use_numba(name: str | None) -> bool:
    """True for the numba back end: `name` None (numba when available), "numba", or "numpy" (False)."""
    if name not in (None, "numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy', got {name!r}")
    if name == "numba" and not HAVE_NUMBA:
        raise ValueError("backend 'numba' asked for, but numba is not installed (or PODA_HW_NO_NUMBA=1)")
    numba = HAVE_NUMBA if name is None else name == "numba"
    if numba:
        compile_kernels()
    return numba


def compiled() -> bool:
    """Whether this process has the kernels compiled (or loaded) already: a caller with little work may then
    take the numba back end for free, and NumPy's otherwise (the figure loader's posture checks)."""
    return _compiled


def source_key() -> str:
    """sha256 (hex, 16 digits) of the `KEYED_SOURCES` files, names and contents."""
    h = hashlib.sha256()
    for path in KEYED_SOURCES:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_base() -> Path:
    """Where the kernels' cache directories go when NUMBA_CACHE_DIR is not set: this package's __pycache__
    (an editable or a virtualenv install owns it, and it lasts as long as the install), or, where that
    cannot be written (a system-wide install), the user's `$XDG_CACHE_HOME/poda_hw` (~/.cache/poda_hw)."""
    own = _PACKAGE / "__pycache__"
    try:
        own.mkdir(exist_ok=True)
        if os.access(own, os.W_OK):
            return own
    except OSError:
        pass
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "poda_hw"


def cache_dir(base: str = "") -> Path:
    """The directory numba caches the kernels in: `<base or cache_base()>/poda_hw-<key>` (base: NUMBA_CACHE_DIR)."""
    return Path(base or cache_base()) / f"poda_hw-{source_key()}"


def _typing_without_blas() -> None:
    """numba sets up its typing at the first compile or cached load and imports `numba.np.arraymath`
    there, whose BLAS probe imports scipy.linalg: 0.2 s of CPU, a fifth of a later run's time to its
    first frame (issue 18), though no kernel here calls BLAS (no `@`, np.dot or np.linalg in a kernel).
    So that module is imported here with scipy.linalg hidden: numba registers no BLAS-backed function
    for this process (a kernel calling one would fail to compile, saying so) and scipy.linalg imports
    as usual afterwards. Nothing to do when either is imported already."""
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  # an import of it raises ImportError
    try:
        importlib.import_module("numba.np.arraymath")
    finally:
        del sys.modules["scipy.linalg"]


def _import_numba() -> Any:
    """numba, imported with scipy hidden if nothing has imported it: numba's import only checks scipy's
    version (~20 ms of CPU of a later run's first frame, issue 18), and no kernel uses scipy. scipy
    imports as usual afterwards (its one other use in numba, `numba.np.linalg`, imports it when called)."""
    if "scipy" in sys.modules or "numba" in sys.modules:
        import numba
        return numba
    sys.modules["scipy"] = None  # type: ignore[assignment]  # an import of it raises ImportError
    try:
        import numba
    finally:
        del sys.modules["scipy"]
    return numba


#: the numba versions whose internals `_machine_code_cache` was checked against (its `FunctionCache`
#: load, `rtsys.initialize`, a dispatcher's `_cache`, `_typeof_ndarray`); any other version takes numba's
#: public path (`_public_cache`): the same kernels and cache directory, its compiler set up at the first load
CHECKED_NUMBA = ("0.68.",)


def _typeof_arrays_without_ma() -> None:
    """numba types a kernel's argument arrays at its first call (`_typeof_ndarray`), asking first whether
    each is a `np.ma.MaskedArray`: numpy's lazy `np.ma` then imports numpy.ma, 35 ms of CPU of a later
    run's first frame (issue 18). Arrays are typed here the same way, that question asked of ndarray's
    subclasses only (a MaskedArray is one): numba's own function for those."""
    import numpy as np
    from numba.core import errors, types
    from numba.core.typing.typeof import _typeof_ndarray, typeof_impl
    from numba.np import numpy_support

    @typeof_impl.register(np.ndarray)
    def typeof_array(val, c):
        if type(val) is not np.ndarray:
            return _typeof_ndarray(val, c)
        try:
            dtype = numpy_support.from_dtype(val.dtype)
        except errors.NumbaNotImplementedError:
            raise errors.NumbaValueError(f"Unsupported array dtype: {val.dtype}") from None
        return types.Array(dtype, val.ndim, numpy_support.map_layout(val), readonly=not val.flags.writeable)


def _public_cache(numba: Any) -> type:
    """numba's own on-disk cache of a kernel (what `cache=True` makes)."""
    from numba.core.caching import FunctionCache
    return FunctionCache


def _runtime(target_context: Any, directory: Path) -> None:
    """numba's runtime set up as `rtsys.initialize` does, its compiled part (NRT's reference counting,
    an LLVM module: 40 ms of CPU to compile, a twentieth of a later run's first frame, issue 18) loaded
    from `directory` as machine code, as a cached kernel is, and compiled and stored there if missing
    (the file keyed on numba's and LLVM's versions and the CPU, as numba keys a kernel's)."""
    from numba import __version__
    from numba.core.compiler_lock import global_compiler_lock
    from numba.core.runtime import nrtdynmod, rtsys
    from numba.core.runtime.nrt import ll  # llvmlite.binding, as numba's runtime uses it

    if rtsys._init:
        return
    config = importlib.import_module("numba.core.config")                   # (typed at run time)
    _nrt_python = importlib.import_module("numba.core.runtime._nrt_python")
    codegen = target_context.codegen()
    key = hashlib.sha256(repr((__version__, ll.llvm_version_info, codegen.magic_tuple())).encode()).hexdigest()[:16]
    path = directory / f"nrt-{key}.pickle"
    with global_compiler_lock:
        if rtsys._init:
            return
        if config.NRT_STATS:
            _nrt_python.memsys_enable_stats()
        for name, address in _nrt_python.c_helpers.items():
            ll.add_symbol(name if name.startswith("_") else f"NRT_{name}", address)
        try:
            library = codegen.unserialize_library(pickle.loads(path.read_bytes()))
        except (OSError, pickle.UnpicklingError, EOFError, ValueError):
            module, library = nrtdynmod.create_nrt_module(target_context)
            library.enable_object_caching()
            library.add_ir_module(module)
            library.finalize()
            try:
                directory.mkdir(parents=True, exist_ok=True)
                part = path.with_name(f"{path.name}.{os.getpid()}")
                part.write_bytes(pickle.dumps(library.serialize_using_object_code(), protocol=-1))
                part.replace(path)
            except OSError:
                pass                        # not stored: the next process compiles it again
        rtsys._library, rtsys._init = library, True


def _machine_code_cache(numba: Any) -> type:
    """numba's on-disk cache of a kernel (`FunctionCache`), with its load set up for machine code only.

    numba's load refreshes its whole compiler first (`target_context.refresh()`: every typing and
    lowering registry, ~0.23 s of CPU, a fifth of a later run's time to its first frame, issue 18), though
    a cached kernel is linked machine code that no registry is consulted for. This load sets up the one
    part of it the machine code needs, numba's runtime (NRT: its allocator's symbols, `_runtime`), and
    leaves the rest to a compile, which refreshes both contexts itself (numba's `CompilerBase`). On a miss
    it first sets the typing up without the BLAS probe (`_typing_without_blas`), as the compile that
    follows would otherwise import scipy.linalg."""
    from numba.core.caching import FunctionCache

    class MachineCodeCache(FunctionCache):
        def load_overload(self, sig, target_context):
            _runtime(target_context, Path(self._cache_path))
            with self._guard_against_spurious_io_errors():
                loaded = self._load_overload(sig, target_context)
            if loaded is None:
                _typing_without_blas()
            return loaded
    return MachineCodeCache


class _LazyCache:
    """A dispatcher's on-disk cache, made at its first use (numba's dispatcher reads `load_overload`,
    `save_overload`, `flush` and `cache_path` of it): most kernels are only ever called from other
    kernels, whose machine code includes them, and a cache costs a source stamp and a test file written
    in its directory (~0.2 ms each, 55 kernels). Made with numba's cache directory set to `directory`
    (`numba.config.CACHE_DIR`, read by its `UserProvidedCacheLocator` then), restored right after."""

    def __init__(self, numba: Any, cache: type, py_func: Callable[..., Any], directory: Path):
        self._numba, self._make, self._py_func, self._directory = numba, cache, py_func, directory
        self._cache: Any = None

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):            # not made yet (a copy's), or a protocol's probe
            raise AttributeError(name)
        if self._cache is None:
            config = self._numba.config
            previous, config.CACHE_DIR = config.CACHE_DIR, str(self._directory)
            try:
                self._cache = self._make(self._py_func)
            finally:
                config.CACHE_DIR = previous
        return getattr(self._cache, name)


def compile_kernels() -> None:
    """Replace every kernel of `poda_hw.compiled` by its numba dispatcher (once; see module doc)."""
    global _compiled
    if _compiled:
        return
    if not HAVE_NUMBA:
        raise RuntimeError("numba is not installed (or PODA_HW_NO_NUMBA=1)")
    for info in pkgutil.iter_modules([str(_PACKAGE)]):
        importlib.import_module(f"{__package__}.{info.name}")
    numba = _import_numba()
    checked = numba.__version__.startswith(CHECKED_NUMBA)
    if checked:
        _typeof_arrays_without_ma()
    cache = (_machine_code_cache if checked else _public_cache)(numba)
    directory = cache_dir(cast(Any, numba.config).CACHE_DIR)   # numba's settings: made at run time
    if sys.stderr is not None and sys.stderr.isatty() and next(directory.rglob("*.nbi"), None) is None:
        print(COMPILING.format(directory=directory), file=sys.stderr, flush=True)
    dispatchers = {id(f): numba.njit(nogil=True, inline="always" if inline else "never")(f)
                   for f, inline in _marked}
    for d in dispatchers.values():
        d._cache = _LazyCache(numba, cache, d.py_func, directory)   # numba's `enable_caching` (cache=True)
    for module in [m for name, m in sys.modules.items() if name.startswith(f"{__package__}.")]:
        for name, value in list(vars(module).items()):
            if isinstance(value, types.FunctionType) and id(value) in dispatchers:
                setattr(module, name, dispatchers[id(value)])
    _compiled = True
