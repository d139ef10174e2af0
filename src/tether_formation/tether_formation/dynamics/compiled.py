"""CasADi functions compiled to C and called through ctypes.

A CasADi call from Python costs tens of microseconds of argument conversion, which is
most of a lockstep control step. The functions used once per step are therefore
generated as C, compiled once with the system C compiler (cached by the hash of the
source) and called with preallocated buffers. Without a compiler, or when
``TF_NO_COMPILE=1``, the plain CasADi call is used; results are identical.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from typing import Sequence

import casadi as ca
import numpy as np


def _cache_dir() -> str:
    base = os.environ.get('TF_CACHE_DIR') or os.path.join(
        os.environ.get('XDG_CACHE_HOME', os.path.expanduser('~/.cache')), 'tether_formation')
    os.makedirs(base, exist_ok=True)
    return base


# The cache keeps this many libraries: a campaign behind a tension lag or on an eccentric
# orbit compiles one world per sample (its masses and lags are constants of the code), so
# without a bound it would grow by one per sample.
CACHE_LIMIT = 400
# A library used this recently is never removed (another process may be loading it).
KEEP_RECENT_S = 60.0


def prune_cache(directory: str, limit: int = CACHE_LIMIT) -> list[str]:
    """Remove the least recently used libraries beyond ``limit``; returns their paths.

    Use is the modification time, which every cache hit renews; libraries used within
    the last ``KEEP_RECENT_S`` stay whatever the count.
    """
    try:
        libs = [os.path.join(directory, f) for f in os.listdir(directory) if f.endswith('.so')]
        dated = sorted(((os.stat(p).st_mtime, p) for p in libs), reverse=True)
    except OSError:
        return []
    removed = []
    now = time.time()
    for mtime, path in dated[limit:]:
        if now - mtime < KEEP_RECENT_S:
            continue
        try:
            os.remove(path)
            removed.append(path)
        except OSError:
            pass  # removed by another process meanwhile
    return removed


def _compile(fn: ca.Function) -> str | None:
    """Path of a shared library implementing ``fn``, or None when no compiler works."""
    compiler = os.environ.get('CC') or shutil.which('cc') or shutil.which('gcc')
    if compiler is None or os.environ.get('TF_NO_COMPILE') == '1':
        return None
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(fn.name() + '.c', {'with_header': False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        with open(os.path.join(tmp, fn.name() + '.c'), 'rb') as f:
            source = f.read()
        digest = hashlib.sha256(source + ca.__version__.encode()).hexdigest()[:20]
        lib = os.path.join(_cache_dir(), f'{fn.name()}_{digest}.so')
        if os.path.exists(lib):
            try:
                os.utime(lib)  # used: the last to be pruned
            except OSError:
                pass
            return lib
        # Processes that miss the same library (the planner's workers) wait for the one
        # compiling it instead of compiling it too. The lock file goes with the compile:
        # a process still waiting on it then finds the library.
        lock_path = lib + '.lock'
        with open(lock_path, 'a') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                if not os.path.exists(lib):
                    src = os.path.join(tmp, fn.name() + '.c')
                    out = lib + f'.{os.getpid()}.tmp'
                    try:
                        subprocess.run([compiler, '-O2', '-fPIC', '-shared', src, '-o', out,
                                        '-lm'], check=True, capture_output=True, timeout=300)
                    except (OSError, subprocess.SubprocessError):
                        return None
                    os.replace(out, lib)  # atomic: a process may be loading it
            finally:
                try:
                    os.remove(lock_path)
                except OSError:
                    pass
        prune_cache(_cache_dir())
        return lib


def external(fn: ca.Function) -> ca.Function:
    """Return an SX function compiled to C and loaded back as a CasADi function.

    Its evaluations give the same numbers about ten times faster than CasADi's virtual
    machine (a per-point Hessian of the planner's NLP: 45 against 3.3 us). Without a
    compiler, or when ``TF_NO_COMPILE=1``, ``fn`` itself is returned. The result has no
    derivatives of its own: it is for functions that are only evaluated.
    """
    lib = _compile(fn)
    if lib is None:
        return fn
    try:
        return ca.external(fn.name(), lib)
    except RuntimeError:  # a library that does not load is as good as none
        return fn


class CompiledFunction:
    """Fast numeric evaluation of a CasADi function with dense inputs and outputs.

    Parameters
    ----------
    fn : casadi.Function
        Any SX/MX function; inputs and outputs are densified.
    compile_c : bool
        Try the C route (default); False forces the CasADi call.
    """

    def __init__(self, fn: ca.Function, compile_c: bool = True) -> None:
        ins = fn.sx_in() if fn.is_a('SXFunction') else fn.mx_in()
        outs = [ca.densify(o) for o in fn.call(ins)]
        self.function = ca.Function(fn.name(), ins, outs)
        self.in_sizes = [int(np.prod(fn.size_in(i))) for i in range(fn.n_in())]
        self.out_shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self.compiled = False
        lib = _compile(self.function) if compile_c else None
        if lib is not None:
            self._bind(lib)

    def _bind(self, path: str) -> None:
        dll = ctypes.CDLL(path)
        name = self.function.name()
        sz = [ctypes.c_longlong() for _ in range(4)]
        work = getattr(dll, name + '_work')
        work.restype = ctypes.c_int
        work(*[ctypes.byref(v) for v in sz])
        n_arg, n_res, n_iw, n_w = (max(int(v.value), 1) for v in sz)
        self._inputs = [np.zeros(n) for n in self.in_sizes]
        self._outputs = [np.zeros(int(np.prod(s))) for s in self.out_shapes]
        dp = ctypes.POINTER(ctypes.c_double)
        self._arg = (dp * n_arg)(*[a.ctypes.data_as(dp) for a in self._inputs])
        self._res = (dp * n_res)(*[r.ctypes.data_as(dp) for r in self._outputs])
        self._iw = (ctypes.c_longlong * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        self._fn = getattr(dll, name)
        self._fn.restype = ctypes.c_int
        self._dll = dll
        self.compiled = True

    def __call__(self, *args: float | Sequence[float] | np.ndarray) -> list[np.ndarray]:
        """Evaluate; returns one flat (column-major) array per output."""
        if not self.compiled:
            return [np.asarray(o).ravel(order='F') for o in self.function.call(list(args))]
        for buf, value in zip(self._inputs, args):
            buf[:] = value
        if self._fn(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f'{self.function.name()}: evaluation failed')
        return [r.copy() for r in self._outputs]


class BlockedMap:
    """A function of one point evaluated at many points, in compiled blocks.

    ``fn`` is mapped over ``block`` points and compiled once (:class:`CompiledFunction`);
    a call pads the last block with its last point and discards what that gives.

    Parameters
    ----------
    fn : casadi.Function
        Of one point: column-vector inputs, any dense outputs.
    block : int
        Points per compiled call.
    """

    def __init__(self, fn: ca.Function, block: int = 64) -> None:
        self.function, self.block = fn, int(block)
        self._shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._compiled: CompiledFunction | None = None  # at the first call

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate at the columns of the (rows, K) inputs; a 1-D input is the same at all.

        Returns one (K, rows, cols) array per output.
        """
        if self._compiled is None:
            self._compiled = CompiledFunction(self.function.map(self.block))
        block = self.block
        count = next(np.shape(a)[1] for a in args if np.ndim(a) == 2)
        blocks = -(-count // block)
        columns = []
        for a in args:
            a = np.asarray(a, dtype=float)
            if a.ndim == 1:
                columns.append(np.tile(a, block))
                continue
            # Each block's points side by side, in the column-major order it reads.
            padded = np.empty((a.shape[0], blocks * block))
            padded[:, :count], padded[:, count:] = a, a[:, -1:]
            columns.append(padded)
        parts = [self._compiled(*(c if c.ndim == 1 else
                                  c[:, j * block:(j + 1) * block].ravel(order='F')
                                  for c in columns))
                 for j in range(blocks)]
        out = []
        for i, (rows, cols) in enumerate(self._shapes):
            # A mapped output is the horizontal concatenation of the per-point matrices.
            flat = np.concatenate([p[i] for p in parts])
            out.append(flat.reshape(blocks * block, cols, rows)[:count].transpose(0, 2, 1))
        return out
