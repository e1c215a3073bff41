"""Safe output files: atomic writes that never clobber without permission.

Every output goes to a temporary file in its destination folder and is renamed
into place, so a failed run leaves no partial file; existing outputs are refused
unless `force`; permissions follow the umask.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = [
    "atomic_write_text",
    "check_not_inputs",
    "check_output_folder",
    "check_output_path",
    "read_input_text",
    "write_files",
]


def check_output_path(path, force: bool = False) -> Path:
    """Refuse a directory, a missing parent folder, or an existing file unless `force`."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file path to write")
    if not path.parent.is_dir():
        if path.parent.exists():
            raise InputError(f"{path}: {path.parent} is a file, expected an output folder")
        raise InputError(f"{path}: folder {path.parent} does not exist")
    if path.exists() and not path.is_file():
        raise InputError(f"{path}: exists and is not a regular file; expected a file path")
    if path.exists() and not force:
        raise InputError(f"{path}: exists; pass --force to overwrite it")
    return path


def check_output_folder(directory, names, force: bool = False) -> dict[str, Path]:
    """Refuse, before any work, a folder that is a file or holds one of the output `names`.

    A missing folder is accepted (write_files creates it); existing outputs are
    refused unless `force`. Returns {name: directory / name}.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputError(f"{directory}: exists and is not a folder (expected an output folder)")
    paths = {name: directory / name for name in names}
    if directory.is_dir():
        for path in paths.values():
            check_output_path(path, force=force)
    return paths


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_not_inputs(outputs, inputs) -> None:
    """Refuse an output path that is one of the input files (even with --force).

    outputs, inputs: iterables of paths (None entries are skipped). Symbolic and
    hard links to an input count as the input.
    """
    ins = [Path(p) for p in inputs if p is not None]
    for out in outputs:
        if out is None:
            continue
        out = Path(out)
        for inp in ins:
            if _same_file(out, inp):
                raise InputError(
                    f"{out}: is the input file {inp}; choose another output path "
                    "(inputs are never overwritten, even with --force)"
                )


def _file_mode() -> int:
    """rw for everyone the umask allows (mkstemp alone would leave 0600)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _stage(path: Path, text: str | bytes, mode: int) -> str:
    """Write `text` (str as UTF-8, or bytes) to a new temporary file next to `path`."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, mode)
        if isinstance(text, bytes):
            with os.fdopen(fd, "wb") as fh:
                fh.write(text)
        else:
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return tmp


def _missing_dirs(directory: Path) -> list[Path]:
    """The folders mkdir(parents=True) would create, deepest first."""
    missing = []
    while not directory.exists():
        missing.append(directory)
        if directory.parent == directory:
            break
        directory = directory.parent
    return missing


def atomic_write_text(path, text: str | bytes, force: bool = False) -> Path:
    """Write `text` (str or bytes) to `path` via a temporary file and a rename."""
    path = check_output_path(path, force)
    try:
        tmp = _stage(path, text, _file_mode())
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({_reason(exc)})") from None
    try:
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise InputError(f"{path}: cannot write ({_reason(exc)})") from None
        raise
    return path


def _reason(exc: OSError) -> str:
    return exc.strerror or exc.__class__.__name__


def write_files(directory, texts: dict[str, str | bytes], force: bool = False) -> list[Path]:
    """Write {file name: text or bytes} into `directory` (created if missing), all or nothing.

    Existing files are refused unless `force`, before anything is written; all
    files are staged as temporary files, then renamed; on failure the staged
    files and any folders this call created are removed.
    """
    directory = Path(directory)
    check_output_folder(directory, texts, force=force)
    created = _missing_dirs(directory)
    mode = _file_mode()
    staged: list[tuple[str, Path]] = []
    try:
        directory.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():
            staged.append((_stage(directory / name, text, mode), directory / name))
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException as exc:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        for folder in created:
            try:
                folder.rmdir()
            except OSError:
                break
        if isinstance(exc, OSError):
            raise InputError(f"{directory}: cannot write output files ({_reason(exc)})") from None
        raise
    return [path for _, path in staged]


def read_input_text(path, expected: str) -> str:
    """The UTF-8 text of an input file (a BOM is accepted).

    InputError, one line naming the file (and line), for a directory, a missing or
    unreadable file, NUL bytes or non-UTF-8 bytes; `expected` names what the file
    should be, e.g. "a UTF-8 CSV text file".
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected {expected}")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except OSError as exc:
        reason = exc.strerror or exc.__class__.__name__
        raise InputError(f"{path}: cannot read ({reason})") from None
    if b"\x00" in raw:
        line = raw[: raw.index(b"\x00")].count(b"\n") + 1
        raise InputError(f"{path}: line {line}: binary data (NUL bytes), expected {expected}")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}), "
            f"expected {expected}"
        ) from None
