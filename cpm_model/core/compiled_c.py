"""CasADi functions as generated C in a cached shared library.

`compile_function` generates C for CasADi functions (CasADi's code generator),
compiles it with the system C compiler (``$CC``, else ``cc``) into a shared library
and loads it with ``casadi.external``. The library lives in
``<system temp dir>/cpm-casadi-<uid>/``, named by the SHA-256 of its source, compiler,
flags and CasADi version, so it is built once per source and machine and reused by
every later session; without a compiler (or when the build fails) the caller falls
back to CasADi's virtual machine.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import ConvergenceError, InputError

__all__ = ["BufferedFunction", "CC_FLAGS", "cache_dir", "compile_function", "evaluate"]

CC_FLAGS = ("-O2", "-fPIC", "-shared")
"""Default compiler flags (optimisation first: callers may pass another level)."""


def cache_dir() -> Path:
    """Folder of the compiled libraries: ``<temp>/cpm-casadi-<uid>``."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"cpm-casadi-{uid}"


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc"))


def compile_function(
    functions: list[ca.Function],
    stem: str,
    flags: tuple[str, ...] = CC_FLAGS,
    *,
    build: bool = True,
    options: dict | None = None,
) -> dict[str, ca.Function] | None:
    """The functions as C in a shared library, loaded with ``casadi.external``.

    The library is ``<temp>/cpm-casadi-<uid>/<stem>-<sha256[:16]>.so``, the hash
    taken over the generated source, the compiler path, `flags` and the CasADi
    version; an existing one is reused (the build writes a temporary file and renames
    it, so concurrent builds are safe). Returns {name: external Function}, or None
    when there is no C compiler (``$CC`` or ``cc``), the build fails, or `build` is
    False and the library is not in the cache yet. options: ``casadi.external``'s
    (e.g. ``{"enable_fd": True}``: finite-difference derivatives, for a graph that must
    be differentiable but whose derivatives are supplied otherwise).
    """
    compiler = _compiler()
    if compiler is None:
        return None
    gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for fun in functions:
        gen.add(fun)
    source = gen.dump()
    key = "\n".join([source, compiler, " ".join(flags), getattr(ca, "__version__", "")])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    folder = cache_dir()
    library = folder / f"{stem}-{digest}.so"
    if not library.exists():
        if not build:
            return None
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as work:
                src = Path(work) / f"{stem}.c"
                src.write_text(source)
                out = Path(work) / "lib.so"
                subprocess.run(
                    [compiler, *flags, str(src), "-o", str(out), "-lm"],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
                os.replace(out, library)
        except (OSError, subprocess.SubprocessError):
            return None
    return {fun.name(): ca.external(fun.name(), str(library), options or {}) for fun in functions}


@lru_cache(maxsize=128)
def _sizes(fun: ca.Function) -> tuple[tuple[int, ...], tuple[int, ...]]:
    return (
        tuple(fun.nnz_in(i) for i in range(fun.n_in())),
        tuple(fun.nnz_out(i) for i in range(fun.n_out())),
    )


def evaluate(fun: ca.Function, *inputs: ArrayLike) -> list[np.ndarray]:
    """fun on float arrays, C-ordered so that their flat order is CasADi's column-major
    nonzeros, through a FunctionBuffer: no DM conversion (that costs ~15 µs an
    argument, more than a compiled Gauss–Newton step)."""
    sizes_in, sizes_out = _sizes(fun)
    buffer, run = fun.buffer()
    held = [np.ascontiguousarray(a, dtype=float).reshape(-1) for a in inputs]
    outputs = [np.empty(size) for size in sizes_out]
    for i, arr in enumerate(held):
        if arr.size != sizes_in[i]:
            raise InputError(f"{fun.name()}: input {i} has {arr.size} values, not {sizes_in[i]}")
        buffer.set_arg(i, arr)  # type: ignore[call-arg, arg-type]  # the stubs lag the API
    for i, arr in enumerate(outputs):
        buffer.set_res(i, arr)  # type: ignore[call-arg, arg-type]
    run()
    if buffer.ret() != 0:
        raise ConvergenceError(f"{fun.name()}: evaluation failed (code {buffer.ret()})")
    return outputs


class BufferedFunction:
    """`fun` evaluated through one FunctionBuffer kept with its arrays (for many calls
    of a small function: no DM conversion, no buffer set-up per call). Inputs: float
    arrays of each input's nonzeros (column-major); outputs: dense column-major copies
    [rows · columns] (structural zeros filled in). Not for concurrent calls."""

    def __init__(self, fun: ca.Function) -> None:
        self.fun = fun
        self._inputs = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self._outputs = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        self._scatter: list[tuple[int, np.ndarray] | None] = []
        for i in range(fun.n_out()):
            sp = fun.sparsity_out(i)
            if sp.is_dense():
                self._scatter.append(None)
            else:
                rows, cols = sp.get_triplet()
                index = np.asarray(rows, dtype=int) + sp.size1() * np.asarray(cols, dtype=int)
                self._scatter.append((sp.numel(), index))
        self._buffer, self._run = fun.buffer()
        for i, arr in enumerate(self._inputs):
            self._buffer.set_arg(i, arr)  # type: ignore[call-arg, arg-type]
        for i, arr in enumerate(self._outputs):
            self._buffer.set_res(i, arr)  # type: ignore[call-arg, arg-type]

    def __call__(self, *inputs: ArrayLike) -> list[np.ndarray]:
        """The outputs of fun at `inputs` (one array of nonzeros per input)."""
        for i, (arr, value) in enumerate(zip(self._inputs, inputs, strict=True)):
            flat = np.ravel(value)
            if flat.size != arr.size:
                raise InputError(
                    f"{self.fun.name()}: input {i} has {flat.size} values, not {arr.size}"
                )
            arr[:] = flat
        self._run()
        if self._buffer.ret() != 0:
            raise ConvergenceError(
                f"{self.fun.name()}: evaluation failed (code {self._buffer.ret()})"
            )
        out = []
        for arr, scatter in zip(self._outputs, self._scatter, strict=True):
            if scatter is None:
                out.append(arr.copy())
            else:
                dense = np.zeros(scatter[0])
                dense[scatter[1]] = arr
                out.append(dense)
        return out

    def __getstate__(self) -> dict[str, ca.Function]:
        return {"fun": self.fun}

    def __setstate__(self, state: dict[str, ca.Function]) -> None:
        BufferedFunction.__init__(self, state["fun"])
