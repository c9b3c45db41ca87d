"""
The compiled kernels built ahead of time: numba's AOT compiler, once per install.

:mod:`kernels` (the search) and :mod:`screen_kernels` (the enumeration's
screen) are numba code. Compiled just in time they cost every new process
numba's import and its first compilation context (about 0.35-0.45 s of CPU
and 90 MB, README, performance) before the first kernel runs, although
their machine code sits in numba's cache. ``scripts/setup.sh`` therefore
also builds their entry points into two extension modules,
``_prebuilt_kernels`` and ``_prebuilt_screens`` (:data:`MODULES`;
``numba.pycc``: numba's ahead-of-time compiler, the
same LLVM pipeline and flags as the JIT, no fastmath, so every value is the
JIT's bit for bit, parity-tested; for the host CPU as the JIT compiles,
where its flags are known, :func:`cpu_flags`, else the generic one), and
the two source modules, when the build matches them, bind those entry
points and do not import numba at all: loading the build takes about a
millisecond.

Which functions: the ones Python calls in a planning process,
:data:`ENTRY_POINTS` (the search loop and its state's table helpers, the
neighbourhood products, the two screens), each with the one signature its
callers pass (read off the JIT dispatchers: :mod:`prebuilt_build`). Every
other function of the two modules stays callable (the tests call a few):
its first call loads the JIT module (:func:`jit_twin`), numba and all.

When the build is used: its stamp (:func:`source_stamp`: a hash of both
sources, numba's and Python's versions, the machine and its CPU's flags)
must equal the one written beside it when it was built; else (an edit, an
upgrade, another CPU, a build never made) the kernels are numba's JIT as
before. ``CAGE_PLANNER_PREBUILT=0`` turns it off. ``numba.pycc`` has been
pending deprecation since numba 0.57; numba is pinned (requirements.txt),
and without the build nothing but the start-up changes.

Build: ``python -m cage_planner.core.prebuilt_build`` (about 30 s; setup.sh runs it).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import os
from pathlib import Path
import sys

HERE = Path(__file__).resolve().parent

#: Per source module (in this package), the extension module built from it and whether
#: its entry points need numba's runtime (NRT: they allocate arrays; the screens do
#: not, and compiled with it their array views cost reference counts, a quarter of
#: their time: the JIT's ``_nrt=False``, which numba.pycc does not read).
MODULES = {'kernels': ('_prebuilt_kernels', True),
           'screen_kernels': ('_prebuilt_screens', False)}

#: The stamp file written beside them: JSON, :func:`source_stamp` of the sources and the
#: exported signatures (what :func:`entry` checks every call's arguments against).
STAMP = HERE / '_prebuilt_kernels.stamp'

#: The sources compiled (names in this package).
SOURCES = tuple(MODULES)

#: Per source module, the functions exported (called from Python in a planning process).
ENTRY_POINTS = {
    'kernels': ('run', 'push_many', 'insert_keys', 'insert_polychora', 'regroup',
                'product_nodes'),
    'screen_kernels': ('screen_tiles', 'screen_all'),
}


def cpu_flags() -> str:
    """
    Return this CPU's instruction-set flags (Linux ``/proc/cpuinfo``), or '' where unknown.

    The module is compiled for the host CPU where they are known (the
    screens' lanes then get its vector instructions), so the stamp carries
    them: on another CPU (an image moved to another machine) the module is
    not used, and numba's JIT compiles for that one instead.
    """
    try:
        with open('/proc/cpuinfo') as info:
            for line in info:
                if line.startswith(('flags', 'Features')):
                    return ' '.join(sorted(line.partition(':')[2].split()))
    except OSError:
        pass
    return ''


def source_stamp() -> str:
    """Return the hash the module must carry: both sources, numba's, Python's, the CPU."""
    import hashlib   # (here: a request that never asks for the kernels does not import it)
    import platform
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update((HERE / f'{name}.py').read_bytes())
    numba_spec = importlib.util.find_spec('numba')
    version = ''
    if numba_spec is not None and numba_spec.origin:   # its version file, not an import
        version_file = Path(numba_spec.origin).with_name('_version.py')
        version = version_file.read_text() if version_file.exists() else ''
    digest.update(version.encode())
    digest.update(f'{sys.version}|{platform.machine()}|{cpu_flags()}'.encode())
    return digest.hexdigest()


@functools.lru_cache(maxsize=None)
def _stamp() -> dict:
    import json
    return json.loads(STAMP.read_text())


@functools.lru_cache(maxsize=None)
def load() -> dict | None:
    """Return ``{source module: its prebuilt extension module}`` if built for these sources."""
    if os.environ.get('CAGE_PLANNER_PREBUILT', '1') == '0':
        return None
    try:
        if _stamp().get('stamp') != source_stamp():
            return None
        return {source: importlib.import_module(f'{__package__}.{name}')
                for source, (name, _) in MODULES.items()}
    except (OSError, ImportError, ValueError):
        return None


def entry(module_name: str, name: str):
    """
    Return the prebuilt ``name`` of ``module_name``, or None when the kernels are the JIT's.

    Numba's AOT wrappers read an argument as the built signature says
    without checking it (an int32 array read as int64 runs off its end), so
    the returned callable checks every argument first (:func:`_checker`:
    about 0.35 us an array) and passes a call that does not match to the JIT
    function instead, which compiles for it: a caller never depends on the
    built types.
    """
    modules = load()
    if modules is None:
        return None
    exported = f'{module_name}__{name}'
    compiled = getattr(modules[module_name], exported)
    fits = _checker(['tuple', _stamp()['signatures'][exported]])

    def call(*args):
        if fits(args):
            return compiled(*args)
        FALLBACKS[exported] = FALLBACKS.get(exported, 0) + 1
        return getattr(jit_twin(module_name), name)(*args)
    call.__name__ = call.__qualname__ = name
    call.__doc__ = f'{module_name}.{name}, prebuilt (cage_planner.core.prebuilt)'
    call.prebuilt = compiled
    return call


#: Calls of a prebuilt entry point that went to the JIT (their arguments did not fit), by name.
FALLBACKS: dict[str, int] = {}


def _checker(spec: list):
    """Return ``fits(value) -> bool``: whether a value is an argument of the type ``spec``."""
    import numpy as np
    kind = spec[0]
    if kind == 'array':
        dtype, ndim, layout, mutable, aligned = np.dtype(spec[1]), spec[2], spec[3], *spec[4:]

        def fits(a):
            if type(a) is not np.ndarray or a.dtype != dtype or a.ndim != ndim:
                return False
            flags = a.flags
            return ((layout != 'C' or flags.c_contiguous) and (layout != 'F' or flags.f_contiguous)
                    and (flags.writeable or not mutable) and (flags.aligned or not aligned))
        return fits
    if kind == 'tuple':
        members = [_checker(member) for member in spec[1]]

        def fits(t):
            return (isinstance(t, tuple) and len(t) == len(members)
                    and all(check(value) for check, value in zip(members, t)))
        return fits
    kinds = {'bool': (bool, np.bool_), 'int': (int, np.integer),
             'float': (float, int, np.floating, np.integer)}[kind]
    if kind == 'int':
        return lambda v: isinstance(v, kinds) and not isinstance(v, (bool, np.bool_))
    return lambda v: isinstance(v, kinds)


@functools.lru_cache(maxsize=None)
def jit_twin(module_name: str):
    """
    Return ``module_name`` executed with numba's JIT (a second module of the same source).

    What a prebuilt module's functions outside :data:`ENTRY_POINTS` call on
    first use; numba's cache is keyed on the source file, so its compiled
    functions are the ones the JIT module would load.
    """
    name = f'{__package__}._jit_{module_name}'
    spec = importlib.util.spec_from_file_location(name, HERE / f'{module_name}.py')
    module = importlib.util.module_from_spec(spec)
    module.__dict__['_FORCE_JIT'] = True
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


class LazyJit:
    """Stand-in for a numba function of a prebuilt module: the first call loads the JIT twin."""

    def __init__(self, module_name: str, function):
        self.module_name, self.py_func = module_name, function
        functools.update_wrapper(self, function)

    def __call__(self, *args):
        return getattr(jit_twin(self.module_name), self.py_func.__name__)(*args)


def stand_in(module_name: str):
    """Return the stand-in of numba's ``njit`` and ``intrinsic`` for a module bound here."""
    def decorator(*args, **options):
        if args and callable(args[0]):
            return LazyJit(module_name, args[0])
        return lambda function: LazyJit(module_name, function)
    return decorator


def use_prebuilt(namespace: dict) -> bool:
    """Whether the module executing ``namespace`` binds the prebuilt kernels (not a JIT twin)."""
    return not namespace.get('_FORCE_JIT') and load() is not None


def bind(module_name: str, namespace: dict) -> None:
    """Point ``module_name``'s entry points (in its ``namespace``) at the prebuilt ones."""
    for name in ENTRY_POINTS[module_name]:
        namespace[name] = entry(module_name, name)
