"""
Build the prebuilt kernels (:mod:`prebuilt`): numba's AOT compiler on the JIT's entry points.

``python -m cage_planner.core.prebuilt_build`` (``scripts/setup.sh`` runs it
after numba has compiled the kernels into its cache): every entry point of
:data:`prebuilt.ENTRY_POINTS` is called once with its callers' types
(:func:`_exercise`), its one signature read off the JIT dispatcher and
exported by ``numba.pycc``; the module is compiled in a temporary
directory, moved beside the sources, and the stamp (the sources' hash and
the signatures, JSON) written last. About 30 s.
"""

from __future__ import annotations

import importlib
import json
import os
from pathlib import Path
import sys

from . import prebuilt
from .prebuilt import ENTRY_POINTS, HERE, MODULES, source_stamp, STAMP


def _spec(numba_type) -> list:
    """Return the JSON form of an argument's numba type (what :func:`_checker` reads)."""
    from numba import types
    if isinstance(numba_type, types.Array):
        return ['array', str(numba_type.dtype), numba_type.ndim, numba_type.layout,
                bool(numba_type.mutable), bool(numba_type.aligned)]
    if isinstance(numba_type, types.Boolean):
        return ['bool']
    if isinstance(numba_type, types.Integer):
        return ['int']
    if isinstance(numba_type, types.Float):
        return ['float']
    if isinstance(numba_type, types.BaseTuple):
        return ['tuple', [_spec(member) for member in numba_type.types]]
    raise TypeError(f'no prebuilt argument of numba type {numba_type}')


def _exercise() -> None:
    """Call every entry point once with its callers' types (the JIT compiles each signature)."""
    import numpy as np
    from . import kernels
    from .immobilizing import warm_up_screen
    from .search import warm_up
    warm_up()          # run, product_nodes
    warm_up_screen()   # screen_tiles, screen_all
    kernels.push_many(*kernels.dummy_push())   # as LoopState.push calls it (the hooks)
    table = np.full(2 * 64, kernels.EMPTY, dtype=np.int64)
    kernels.insert_keys(table, np.arange(5, dtype=np.int64))
    kernels.insert_polychora(table, np.arange(5, dtype=np.int64), kernels.PUSHED)
    kernels.regroup(table, 128)


def build(verbose: bool = False) -> list[Path]:
    """Compile :data:`ENTRY_POINTS` into the extension modules, stamp them; return their paths."""
    import shutil
    import tempfile
    import warnings
    os.environ['CAGE_PLANNER_PREBUILT'] = '0'   # this process compiles with the JIT's modules
    prebuilt.load.cache_clear()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')   # numba.pycc's pending deprecation
        from numba.pycc import CC
    _exercise()
    signatures, compilers = {}, []
    for module_name, names in ENTRY_POINTS.items():
        extension, nrt = MODULES[module_name]
        cc = CC(extension)
        cc.verbose = verbose
        cc.use_nrt = nrt
        if prebuilt.cpu_flags():   # the stamp carries them: the host's code runs here only
            cc.target_cpu = 'host'
        compilers.append((extension, cc))
        module = importlib.import_module(f'{__package__}.{module_name}')
        for name in names:
            dispatcher = getattr(module, name)
            if len(dispatcher.signatures) != 1:
                raise RuntimeError(f'{module_name}.{name} has {len(dispatcher.signatures)} '
                                   'signatures; the prebuilt module exports one')
            signature = dispatcher.signatures[0]
            result = dispatcher.overloads[signature].signature.return_type
            cc.export(f'{module_name}__{name}', result(*signature))(dispatcher.py_func)
            signatures[f'{module_name}__{name}'] = [_spec(arg) for arg in signature]
    stamp = source_stamp()
    STAMP.unlink(missing_ok=True)   # never a new stamp beside an old module
    targets = []
    with tempfile.TemporaryDirectory() as tmp:
        for extension, cc in compilers:
            cc.output_dir = tmp
            cc.compile()
            built = next(Path(tmp).glob(f'{extension}.*'))
            targets.append(HERE / built.name)
            shutil.move(str(built), targets[-1])
    STAMP.write_text(json.dumps({'stamp': stamp, 'signatures': signatures}, indent=1) + '\n')
    return targets


if __name__ == '__main__':
    print(build(verbose='-v' in sys.argv[1:]))
