"""CasADi Functions compiled to C once and cached: the one compiler cache of cpm.

`compile_function` writes the functions' C source, builds a shared library with the
system's C compiler (``$CC`` or ``cc``) and loads it with ``casadi.external``; the
library is cached under the temporary folder by a hash of the source, the compiler
and its flags, so a second session reuses it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compile_function"]

_CC_FLAGS = ("-O2", "-fPIC", "-shared")


def _cache_dir() -> Path:
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"cpm-casadi-{uid}"


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc"))


def compile_function(functions: list[ca.Function], stem: str) -> dict[str, ca.Function] | None:
    """The functions as C in a shared library, loaded with ``casadi.external``.

    The library is ``<temp>/cpm-casadi-<uid>/<stem>-<sha256[:16]>.so``, the hash
    taken over the generated source, the compiler path and flags; an existing one
    is reused (the build writes a temporary file and renames it, so concurrent
    builds are safe). Returns {name: external Function}, or None when there is no
    C compiler (``$CC`` or ``cc``) or the build fails.
    """
    compiler = _compiler()
    if compiler is None:
        return None
    gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for fun in functions:
        gen.add(fun)
    source = gen.dump()
    key = "\n".join([source, compiler, " ".join(_CC_FLAGS), getattr(ca, "__version__", "")])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    folder = _cache_dir()
    library = folder / f"{stem}-{digest}.so"
    if not library.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as work:
                src = Path(work) / f"{stem}.c"
                src.write_text(source)
                out = Path(work) / "lib.so"
                subprocess.run(
                    [compiler, *_CC_FLAGS, str(src), "-o", str(out), "-lm"],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
                os.replace(out, library)
        except (OSError, subprocess.SubprocessError):
            return None
    return {fun.name(): ca.external(fun.name(), str(library)) for fun in functions}
