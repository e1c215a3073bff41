"""Safe input and output files.

Inputs: only regular files are read (a FIFO, a device or a directory is refused
before it is opened, so nothing blocks), and at most `MAX_INPUT_BYTES`.

Outputs: every output goes to a temporary file in its destination folder and is
then published under its final name, so a failed run leaves no partial file;
permissions follow the umask. Without `force` the publishing step itself refuses
to replace anything (`renameat2(RENAME_NOREPLACE)`, else a hard link of the
temporary file), so of several runs racing for one new output exactly one wins
and the others get InputError. With `force` an existing output (or a symbolic
link at its path) is replaced by `os.replace`. An input is never an output,
with or without `force`, and nothing is written into /dev, /proc or /sys
(`SYSTEM_FOLDERS`: the real path and every hop of a link chain are checked), so
``--out /dev/stdout --force`` cannot replace a system link.

Guarantees of a multi-file write (`write_files`), also when the run is killed: a
new output folder is built in a hidden temporary folder beside it and published
with one rename, so it appears whole or not at all. Into an existing folder the
files are staged first, a journal records each publish (and a hard-linked
backup of each file `force` replaces), and the files are published one by one;
a failure undoes what was published, and a run killed in between is rolled back
from its journal by the next cpm run that writes there (`clean_stale_temporaries`),
so the folder holds the old set or the new set. Every temporary is named
``.cpm-tmp-<host>-<pid>-<token>...``; those of dead processes are removed by the
next run that writes into the folder, those of live ones are left alone.
Assumption: process kills, not power loss (nothing is fsynced).

Every failure is an InputError whose one-line message names the path; a symbolic
link loop anywhere in a path is reported as such, never as a traceback.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import socket
import stat
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from cpm_model.core.exceptions import CpmError, InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "MAX_INPUT_BYTES",
    "MAX_NESTING",
    "SYSTEM_FOLDERS",
    "TEMP_PREFIX",
    "atomic_write_text",
    "check_folder_outputs_writable",
    "check_nesting",
    "check_not_inputs",
    "check_output_folder",
    "check_output_path",
    "check_outputs_writable",
    "clean_stale_temporaries",
    "json_text",
    "parse_toml",
    "read_input_bytes",
    "read_input_text",
    "read_input_toml",
    "shorten",
    "write_files",
]

MAX_INPUT_BYTES = 256 * 2**20
"""Largest input file read, bytes (256 MiB: a ball-bar CSV of 10^6 poses is ~40 MB)."""

_MIB = 2**20


def shorten(text: object, limit: int = 80) -> str:
    """`text` (str() of it) on one line, cut to about `limit` characters.

    Whitespace runs become one space; a longer text keeps its head and ends with
    "..." and its length, e.g. "1234...(1000000 characters)", for echoing user
    values in error messages. Bounded work: of a long str only the head is
    copied, and a list or tuple is rendered item by item until the limit is
    reached (its length is then given in items).
    """
    if isinstance(text, list | tuple) and not isinstance(text, str):
        return _shorten_items(text, limit)
    if not isinstance(text, str):
        text = str(text)
    head = text[: 4 * limit + 64]
    one_line = " ".join(head.split())
    if len(text) == len(head) and len(one_line) <= limit:
        return one_line
    size = len(one_line) if len(text) == len(head) else len(text)
    tail = f"... ({size} characters)"
    return one_line[: max(limit - len(tail), 8)] + tail


def _shorten_items(items: list[Any] | tuple[Any, ...], limit: int) -> str:
    """repr of a list or tuple on one line, about `limit` characters, built item by item."""
    opening, closing = ("[", "]") if isinstance(items, list) else ("(", ")")
    text = opening
    for k, item in enumerate(items):
        if isinstance(item, str):
            piece = repr(item[: limit + 1])
        else:
            piece = shorten(item, limit)
        text += (", " if k else "") + piece
        if len(text) > limit:
            tail = f"... ({len(items)} items)"
            return " ".join(text.split())[: max(limit - len(tail), 8)] + tail
    return shorten(text + closing, limit)


def _reason(exc: OSError) -> str:
    if exc.errno == errno.ELOOP:
        return "symbolic link loop"
    return exc.strerror or exc.__class__.__name__


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


# ------------------------------------------------------------------ outputs
def _dangling(path: str) -> str:
    """Why the symbolic link `path` cannot be followed: a loop or a missing target."""
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "is a symbolic link loop"
        try:
            target = os.readlink(path)
        except OSError:
            target = "?"
        return f"is a dangling symbolic link to {shorten(target)}"
    return ""


SYSTEM_FOLDERS = ("/dev", "/proc", "/sys")
"""Folders no output is written into, directly, through a folder link or a link chain."""


def _in_system(path: str) -> bool:
    return any(path == top or path.startswith(top + os.sep) for top in SYSTEM_FOLDERS)


def _system_place(path: str) -> str | None:
    """The first place in /dev, /proc or /sys that the output `path` leads to: its
    real path, or any hop of the symbolic link chain at it (e.g. /dev/stdout ->
    /proc/self/fd/1 -> a regular file); None if there is none."""
    try:
        real = os.path.realpath(path)
    except (OSError, ValueError, RuntimeError):
        real = os.path.abspath(path)
    current = os.path.abspath(path)
    for place in (real, current):
        if _in_system(place):
            return place
    for _ in range(40):  # the kernel's limit on a link chain
        try:
            target = os.readlink(current)
        except (OSError, ValueError):
            return None
        try:
            folder = os.path.realpath(os.path.dirname(current))
        except (OSError, ValueError, RuntimeError):
            folder = os.path.dirname(current)
        current = os.path.normpath(os.path.join(folder, target))
        if _in_system(current):
            return current
    return None


def _check_folder(path: str, folder: str, make_dirs: bool) -> None:
    """Refuse an output folder that is a file, a link loop, or missing (unless `make_dirs`)."""
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        if not make_dirs:
            raise InputError(f"{path}: folder {folder} does not exist") from None
        parent = os.path.dirname(folder.rstrip(os.sep)) or "."
        if parent == folder:
            raise InputError(f"{path}: folder {folder} does not exist") from None
        _check_folder(path, parent, make_dirs)
        return
    except NotADirectoryError:
        raise InputError(f"{path}: a part of {folder} is a file, expected folders") from None
    except OSError as exc:
        raise InputError(f"{path}: folder {folder}: {_reason(exc)}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: {folder} is a file, expected an output folder")


def _check_existing(path: Path, mode: int, force: bool) -> None:
    """Refuse an existing output `path` (`mode`: its stat mode, a link's target's): a
    directory, anything but a regular file, or (unless `force`) a regular file."""
    if stat.S_ISDIR(mode):
        raise InputError(f"{path}: is a directory, expected a file path to write")
    if not stat.S_ISREG(mode):
        raise InputError(
            f"{path}: exists and is not a regular file ({_kind(mode)}); expected a file path"
        )
    if not force:
        raise InputError(f"{path}: exists; pass --force to overwrite it")


def _is_folder(path: Path) -> bool:
    try:
        return os.path.isdir(path)
    except (OSError, ValueError):
        return False


def check_output_path(
    path: str | os.PathLike[str], force: bool = False, make_dirs: bool = False
) -> Path:
    """Refuse an output path that cannot or may not be written; returns it as a Path.

    Refused: a path ending in "/" (it names a folder), a directory, anything but a
    regular file or a symbolic link at the path (devices, FIFOs: even with
    `force`), a missing folder (unless `make_dirs`: it will be created) or a file
    where a folder should be; without `force` also an existing file and a
    symbolic link (dangling, a loop or not).
    """
    text = os.fspath(path)
    if text.endswith(os.sep) or (os.altsep and text.endswith(os.altsep)):
        raise InputError(
            f"{text}: ends with '{os.sep}', so it names a folder; expected a file path"
        )
    path = Path(text)
    if _is_folder(path.parent):  # a killed run's outputs are rolled back before the checks
        clean_stale_temporaries(path.parent)
    try:
        lst = os.lstat(path)
    except FileNotFoundError:
        lst = None
    except NotADirectoryError:
        _check_folder(text, os.path.dirname(text) or ".", make_dirs)
        raise InputError(f"{path}: a part of its folder is a file, expected folders") from None
    except OSError as exc:  # e.g. a loop among the folders
        raise InputError(f"{path}: cannot use this path ({_reason(exc)})") from None
    if lst is not None and stat.S_ISLNK(lst.st_mode):
        broken = _dangling(text)
        if broken and not force:
            raise InputError(f"{path}: {broken}; pass --force to replace the link")
        if not broken:
            _check_existing(path, os.stat(path).st_mode, force)
    elif lst is not None:
        _check_existing(path, lst.st_mode, force)
    _check_folder(str(path), str(path.parent), make_dirs)
    system = _system_place(text)
    if system is not None:
        raise InputError(
            f"{path}: leads into {shorten(system)}; cpm writes no output into /dev, /proc or "
            "/sys (even with --force): choose a regular file elsewhere"
        )
    return path


def check_output_folder(
    directory: str | os.PathLike[str], names: Iterable[str], force: bool = False
) -> dict[str, Path]:
    """Refuse, before any work, a folder that is a file or a dangling link, or that holds
    one of the output `names` (unless `force`); every output passes `check_output_path`.

    A missing folder is accepted (write_files creates it). Returns {name: directory / name}.
    """
    directory = Path(directory)
    try:
        dir_st = os.stat(directory)
    except FileNotFoundError:
        dir_st = None
    except OSError as exc:
        raise InputError(f"{directory}: cannot use this output folder ({_reason(exc)})") from None
    if dir_st is None and os.path.islink(directory):
        raise InputError(f"{directory}: {_dangling(str(directory))}; expected an output folder")
    if dir_st is not None and not stat.S_ISDIR(dir_st.st_mode):
        raise InputError(f"{directory}: exists and is not a folder (expected an output folder)")
    paths = {name: directory / name for name in names}
    for path in paths.values():
        check_output_path(path, force=force, make_dirs=True)
    return paths


def _identity(path: str | os.PathLike[str]) -> tuple[Any, ...]:
    """(device, inode) of the file `path` names (links followed), else its real path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except (OSError, ValueError):
        pass
    try:
        return ("path", os.path.realpath(os.path.abspath(path)))
    except (OSError, ValueError, RuntimeError):
        return ("path", os.path.abspath(path))


def check_not_inputs(
    outputs: Iterable[str | os.PathLike[str] | None],
    inputs: Iterable[str | os.PathLike[str] | None],
) -> None:
    """Refuse an output path that is one of the input files (even with --force).

    outputs, inputs: iterables of paths (None entries are skipped). Symbolic and
    hard links to an input count as the input; symbolic link loops are compared
    by path and never raise anything but InputError.
    """
    ins = [(Path(p), _identity(p)) for p in inputs if p is not None]
    for out in outputs:
        if out is None:
            continue
        ident = _identity(out)
        for inp, inp_ident in ins:
            if ident == inp_ident:
                raise InputError(
                    f"{out}: is the input file {inp}; choose another output path "
                    "(inputs are never overwritten, even with --force)"
                )


def _probe_folder(path: str, make_dirs: bool) -> None:
    """Create and remove a temporary file in the folder `path` will be written to."""
    folder = os.path.dirname(os.path.abspath(path))
    while make_dirs and not os.path.isdir(folder):
        folder = os.path.dirname(folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_temp_base() + ".check.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"{path}: cannot write in folder {folder} ({_reason(exc)})") from None
    os.close(fd)
    os.unlink(tmp)


def check_outputs_writable(
    paths: Iterable[str | os.PathLike[str] | None],
    force: bool = False,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    make_dirs: bool = False,
) -> list[Path]:
    """Pre-flight check of every output a command will write, before any work.

    paths: every output file (derived ones included: reports, figures); None
    entries are skipped. Each must pass `check_output_path(path, force,
    make_dirs)`, none may be one of `inputs` (`check_not_inputs`), and a file must
    be creatable in each folder (in the nearest existing one when `make_dirs`):
    a read-only or full-quota folder is found here, not after the computation.
    Returns the paths as Path objects. A file system that fills up later is
    still reported when writing.
    """
    paths = [p for p in paths if p is not None]
    out = [check_output_path(p, force, make_dirs) for p in paths]
    check_not_inputs(paths, inputs)
    seen: set[str] = set()
    for p in paths:
        folder = os.path.dirname(os.path.abspath(p))
        if folder not in seen:
            seen.add(folder)
            _probe_folder(os.fspath(p), make_dirs)
    return out


def check_folder_outputs_writable(
    directory: str | os.PathLike[str],
    names: Iterable[str],
    force: bool = False,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
) -> dict[str, Path]:
    """Pre-flight check of the files `names` a command writes into `directory`.

    `check_output_folder` (the folder may be missing: it will be created) and
    `check_outputs_writable(..., make_dirs=True)` on every file; neither the folder
    nor any file may be one of `inputs`. Returns {name: directory / name}.
    """
    paths = check_output_folder(directory, names, force=force)
    check_not_inputs([directory], inputs)
    check_outputs_writable(paths.values(), force=force, inputs=inputs, make_dirs=True)
    return paths


def _file_mode() -> int:
    """rw for everyone the umask allows (mkstemp alone would leave 0600)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


# ------------------------------------------------------------------ temporaries
TEMP_PREFIX = ".cpm-tmp-"
"""Start of the name of every temporary file or folder cpm creates beside an output."""

_HOST = hashlib.sha256(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]
_TEMP_NAME = re.compile(r"^\.cpm-tmp-([0-9a-f]{8})-(\d+)-([0-9a-f]{12})(\..*)?$", re.DOTALL)
_PAUSE_ENV = "CPM_TEST_PUBLISH_PAUSE_S"  # tests only: seconds to sleep between two publishes


def _temp_base() -> str:
    """A fresh temporary-name stem: prefix, host tag, this process's id, a random token."""
    return f"{TEMP_PREFIX}{_HOST}-{os.getpid()}-{secrets.token_hex(6)}"


def _pid_alive(pid: int) -> bool:
    """False only when no process `pid` exists (this host); True when unsure."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True
    return True


def _remove_entry(path: str) -> None:
    """Remove the file, link or folder tree `path` (links are not followed); best effort."""
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            shutil.rmtree(path, ignore_errors=True)
        else:
            os.unlink(path)
    except OSError:
        pass


def _roll_back(folder: str, journal: str) -> None:
    """Undo the publishes recorded in the journal file `journal` of a killed run.

    Each entry names an output, the (device, inode) of the file the run staged
    for it and its backup of the file it replaced (or None): an output that is
    still the staged file gets its backup back, or is removed; any other file at
    the name (the old one, or one written since) is left alone. Idempotent.
    """
    try:
        record = json.loads(read_input_bytes(journal, "a cpm journal", limit=16 * _MIB))
        entries = record["entries"]
    except (InputError, ValueError, KeyError, TypeError):
        return  # unreadable: written only before the first publish, so nothing to undo
    for entry in entries:
        try:
            path = os.path.join(folder, entry["name"])
            ident = (int(entry["dev"]), int(entry["ino"]))
            backup = entry["backup"]
        except (KeyError, TypeError, ValueError):
            continue
        if os.sep in entry["name"] or not _same_inode(Path(path), ident):
            continue
        try:
            if backup is not None:
                os.replace(os.path.join(folder, os.path.basename(backup)), path)
            else:
                os.unlink(path)
        except OSError:
            pass


def clean_stale_temporaries(folder: str | os.PathLike[str]) -> list[str]:
    """Remove cpm's temporaries in `folder` left by killed runs; returns their names.

    Only entries named `TEMP_PREFIX` + this host's tag + a process id that no
    longer exists, owned by this user, are touched (a live run's are ignored). A
    killed multi-file publish is rolled back first from its journal (outputs it
    had published are removed or get the replaced file back), then its staged
    files, backups and folders are removed. Cleaners take turns through a lock
    on the folder; a busy or unreadable folder is left for the next run.
    """
    folder = os.fspath(folder) or "."
    groups: dict[str, list[str]] = {}
    try:
        with os.scandir(folder) as it:
            for entry in it:
                match = _TEMP_NAME.match(entry.name)
                if match is None or match.group(1) != _HOST:
                    continue
                try:
                    if entry.stat(follow_symlinks=False).st_uid != os.geteuid():
                        continue
                except OSError:
                    continue
                if not _pid_alive(int(match.group(2))):
                    base = f"{TEMP_PREFIX}{_HOST}-{match.group(2)}-{match.group(3)}"
                    groups.setdefault(base, []).append(entry.name)
    except OSError:
        return []
    if not groups:
        return []
    try:
        lock = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return []
    removed: list[str] = []
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return []  # another run is cleaning this folder
        for base, names in groups.items():
            if base + ".journal" in names:
                _roll_back(folder, os.path.join(folder, base + ".journal"))
            for name in sorted(names, key=lambda n: n.endswith(".journal")):  # journal last
                _remove_entry(os.path.join(folder, name))
                removed.append(name)
    finally:
        os.close(lock)
    return removed


def _stage(path: Path, text: str | bytes, mode: int) -> str:
    """Write `text` (str as UTF-8, or bytes) to a new temporary file next to `path`."""
    fd, tmp = tempfile.mkstemp(prefix=_temp_base() + ".", suffix=".tmp", dir=path.parent)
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


_AT_FDCWD = -100
_RENAME_NOREPLACE = 1


def _renameat2_function() -> Any:
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2_function()
_NO_FLAG = (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP)
_NO_LINKS = (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK)


def _rename_noreplace(tmp: str, path: Path) -> None:
    """Move `tmp` (a file or a folder) to `path`; FileExistsError if anything exists at
    `path`, atomically.

    renameat2(RENAME_NOREPLACE) where the kernel and the file system have it; else
    for a folder an empty folder claims the name (mkdir fails if it exists) and
    the rename replaces it; for a file a hard link (fails if the name exists) and
    removal of `tmp`, or on a file system without hard links an exclusive-create
    placeholder claims the name first.
    """
    if _RENAMEAT2 is not None:
        src, dst = os.fsencode(tmp), os.fsencode(path)
        if _RENAMEAT2(_AT_FDCWD, src, _AT_FDCWD, dst, _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err == errno.ENOTEMPTY:
            err = errno.EEXIST
        if err == errno.EEXIST:
            raise FileExistsError(err, os.strerror(err), str(path))
        if err not in _NO_FLAG:
            raise OSError(err, os.strerror(err), str(path))
    if os.path.isdir(tmp) and not os.path.islink(tmp):
        os.mkdir(path, 0o700)
        try:
            os.rename(tmp, path)
        except BaseException:
            os.rmdir(path)
            raise
        return
    try:
        os.link(tmp, path)
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        try:
            os.replace(tmp, path)
        except BaseException:
            os.unlink(path)
            raise
        return
    os.unlink(tmp)


def _publish(tmp: str, path: Path, force: bool) -> None:
    """Give the staged file (or folder) `tmp` its final name: replace only when `force`."""
    if force:
        os.replace(tmp, path)
        return
    try:
        _rename_noreplace(tmp, path)
    except FileExistsError:
        raise InputError(
            f"{path}: exists (written meanwhile by another program); pass --force to overwrite it"
        ) from None


# ------------------------------------------------------------------ JSON outputs
def json_text(obj: Any, target: str = "JSON output", indent: int | None = 2) -> str:
    """The JSON text of `obj` for a file or stdout: never a non-finite number.

    numpy arrays and scalars are written as lists and numbers. NaN and ±inf have no
    JSON form, and ``json.dumps`` would write them as the non-standard ``NaN`` and
    ``Infinity``: a value that may be undefined is stored as None (null) by its
    producer (`cpm_model.core.jsonable.to_json_builtin` does so for reports); any other
    non-finite number is a CpmError naming `target` and its key path, e.g.
    ``fit.json: report.rms_um: expected a finite number …, got nan``. A text with `indent` ends with
    a newline.
    """
    try:
        text = json.dumps(obj, indent=indent, allow_nan=False, default=_json_builtin)
    except ValueError:
        where, value = _non_finite_path(obj)
        raise CpmError(
            f"{target}: {where}: expected a finite number (or null for an undefined value) "
            f"in a JSON output, got {value}"
        ) from None
    return text + "\n" if indent is not None else text


def _json_builtin(value: Any) -> Any:
    """numpy arrays and scalars as lists and Python numbers (json.dumps default)."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _non_finite_path(obj: Any) -> tuple[str, float]:
    """(key path ``a.b[2]``, value) of the first non-finite number in `obj`."""
    stack: list[tuple[Any, str]] = [(obj, "")]
    while stack:
        value, path = stack.pop()
        if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
            value = value.tolist()
        if isinstance(value, float) and not math.isfinite(value):
            return path or "value", value
        if isinstance(value, dict):
            items = [(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()]
        elif isinstance(value, list | tuple):
            items = [(v, f"{path}[{k}]") for k, v in enumerate(value)]
        else:
            continue
        stack.extend(reversed(items))
    return "value", math.nan  # pragma: no cover - json.dumps refused a finite object


def atomic_write_text(path: str | os.PathLike[str], text: str | bytes, force: bool = False) -> Path:
    """Write `text` (str or bytes) to `path` via a temporary file; no-clobber unless `force`.

    Stale temporaries of killed runs in the folder are removed first
    (`clean_stale_temporaries`)."""
    path = check_output_path(path, force)
    clean_stale_temporaries(path.parent)
    try:
        tmp = _stage(path, text, _file_mode())
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({_reason(exc)})") from None
    try:
        _publish(tmp, path, force)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise InputError(f"{path}: cannot write ({_reason(exc)})") from None
        raise
    return path


def _missing_dirs(directory: Path) -> list[Path]:
    """The folders mkdir(parents=True) would create, deepest first."""
    missing = []
    while not directory.exists() and not directory.is_symlink():
        missing.append(directory)
        if directory.parent == directory:
            break
        directory = directory.parent
    return missing


def _backup(path: Path, name: str) -> str | None:
    """A copy of the existing regular file `path` under `name` in its folder: a hard
    link, else a copy of its bytes and mode (None if there is no such file)."""
    if not path.is_file() or path.is_symlink():
        return None
    backup = str(path.with_name(name))
    try:
        os.link(path, backup)
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        shutil.copy2(path, backup)
    return backup


def _same_inode(path: Path, ident: tuple[int, int]) -> bool:
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return (st.st_dev, st.st_ino) == ident


def _pause() -> None:
    """Tests only: sleep CPM_TEST_PUBLISH_PAUSE_S seconds between two staged files (new
    folder) or two publishes (existing folder), so a test can kill a run in between."""
    delay = os.environ.get(_PAUSE_ENV)
    if delay:
        time.sleep(float(delay))


def write_files(
    directory: str | os.PathLike[str], texts: Mapping[str, str | bytes], force: bool = False
) -> list[Path]:
    """Write {file name: text or bytes} into `directory` (created if missing), whole or
    not at all.

    Every path is checked (`check_output_path`) before anything is written, and
    stale temporaries of killed runs are cleaned (`clean_stale_temporaries`).

    - `directory` missing: the files (and the missing folders) are written into a
      fresh temporary folder beside the first missing folder and published with
      one rename, so the folder appears whole or not at all, even if the run is
      killed.
    - `directory` exists: all files are staged as temporaries in it, replaced files
      get backups (hard links) and a journal of the publishes is written, then each
      file is published (no-clobber unless `force`). A failure removes what this
      call published and puts the replaced files back; a run killed part-way is
      rolled back from its journal by the next cpm run that writes into the folder,
      so the folder holds the old set or the new set of these files, whole.
    """
    directory = Path(directory)
    check_output_folder(directory, texts, force=force)
    missing = _missing_dirs(directory)
    if missing:
        written = _write_new_folder(directory, missing, texts, force)
        if written is not None:
            return written
    return _write_into_folder(directory, texts, force)


def _write_error(directory: Path, exc: BaseException) -> None:
    if isinstance(exc, InputError):
        raise exc
    if isinstance(exc, OSError):
        raise InputError(f"{directory}: cannot write output files ({_reason(exc)})") from None
    raise exc


def _write_new_folder(
    directory: Path, missing: list[Path], texts: Mapping[str, str | bytes], force: bool
) -> list[Path] | None:
    """Publish `directory` (whose missing folders are `missing`, deepest first) with one
    rename of a finished temporary folder; None if the first missing folder was
    created meanwhile (then the files go in one by one)."""
    top = missing[-1]
    parent = top.parent
    parts = directory.parts[len(parent.parts) :]
    if ".." in parts:
        raise InputError(
            f"{directory}: '..' after a folder that does not exist; expected a plain folder path"
        )
    clean_stale_temporaries(parent)
    staging = parent / (_temp_base() + ".d")
    mode = _file_mode()
    try:
        os.mkdir(staging, 0o700)
        inner = staging.joinpath(*parts)
        for k in range(1, len(parts) + 1):
            os.mkdir(staging.joinpath(*parts[:k]), 0o777)
        for k, (name, text) in enumerate(texts.items()):
            if k:
                _pause()
            os.rename(_stage(inner / name, text, mode), inner / name)
        try:
            _publish(str(staging / parts[0]), top, False)
        except InputError:
            if not os.path.isdir(top):
                raise
            return None  # the folder appeared meanwhile: fill it file by file
    except BaseException as exc:
        shutil.rmtree(staging, ignore_errors=True)
        _write_error(directory, exc)
    finally:
        if os.path.isdir(staging):
            shutil.rmtree(staging, ignore_errors=True)
    return [directory / name for name in texts]


def _write_into_folder(
    directory: Path, texts: Mapping[str, str | bytes], force: bool
) -> list[Path]:
    """Publish `texts` into the existing folder `directory` file by file, journalled."""
    clean_stale_temporaries(directory)
    mode = _file_mode()
    base = _temp_base()
    staged: list[tuple[str, Path, tuple[int, int]]] = []
    backups: dict[Path, str | None] = {}
    published: list[tuple[Path, tuple[int, int]]] = []
    journal = directory / (base + ".journal")
    try:
        for name, text in texts.items():
            tmp = _stage(directory / name, text, mode)
            st = os.lstat(tmp)
            staged.append((tmp, directory / name, (st.st_dev, st.st_ino)))
        for k, (_, path, _) in enumerate(staged):
            backups[path] = _backup(path, f"{base}.{k}.bak") if force else None
        record = {
            "entries": [
                {
                    "name": path.name,
                    "dev": ident[0],
                    "ino": ident[1],
                    "backup": None if (saved := backups[path]) is None else os.path.basename(saved),
                }
                for _, path, ident in staged
            ]
        }
        part = directory / (base + ".part")
        with open(part, "x", encoding="utf-8") as fh:
            json.dump(record, fh)
        os.rename(part, journal)
        for k, (tmp, path, ident) in enumerate(staged):
            if k:
                _pause()
            _publish(tmp, path, force)
            published.append((path, ident))
        os.unlink(journal)  # the commit: from here on the new set stays
    except BaseException as exc:
        for path, ident in reversed(published):
            backup = backups.get(path)
            if not _same_inode(path, ident):
                continue
            if backup is not None:
                os.replace(backup, path)
            else:
                path.unlink(missing_ok=True)
        for tmp, _, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        for leftover in (journal, directory / (base + ".part"), *backups.values()):
            if leftover is not None:
                Path(leftover).unlink(missing_ok=True)
        _write_error(directory, exc)
    for backup in backups.values():
        if backup is not None:
            Path(backup).unlink(missing_ok=True)
    return [path for _, path, _ in staged]


# ------------------------------------------------------------------ inputs
def read_input_bytes(
    path: str | os.PathLike[str],
    expected: str,
    limit: int = MAX_INPUT_BYTES,
    error: type[InputError] = InputError,
) -> bytes:
    """The bytes of the regular file `path`, at most `limit` bytes.

    Refused with `error` (one line naming the path) before anything is opened: a
    missing file, a dangling link or a link loop, a directory, a FIFO, a device
    or a socket, a file larger than `limit`. The file is opened non-blocking and
    checked again through its descriptor, so a swap for a FIFO cannot block.
    `expected` names what the file should be, e.g. "a UTF-8 CSV text file".
    """
    text = os.fspath(path)
    try:
        st = os.stat(text)
    except FileNotFoundError:
        if os.path.islink(text):
            raise error(f"{text}: file not found ({_dangling(text)[5:]})") from None
        raise error(f"{text}: file not found") from None
    except OSError as exc:
        raise error(f"{text}: cannot read ({_reason(exc)})") from None
    except ValueError:  # an embedded NUL in the name
        raise error(f"{shorten(repr(text))}: not a usable file name") from None
    _check_input_stat(text, st, expected, limit, error)
    try:
        fd = os.open(text, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{text}: cannot read ({_reason(exc)})") from None
    try:
        _check_input_stat(text, os.fstat(fd), expected, limit, error)
        os.set_blocking(fd, True)
        chunks = []
        size = 0
        while size <= limit:
            chunk = os.read(fd, min(limit + 1 - size, 16 * _MIB))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise error(f"{text}: cannot read ({_reason(exc)})") from None
    finally:
        os.close(fd)
    if size > limit:
        raise error(_too_large(text, limit))
    return b"".join(chunks)


def _too_large(path: str, limit: int) -> str:
    return (
        f"{path}: larger than the {limit / _MIB:g} MiB limit for input files "
        "(split the campaign into smaller files)"
    )


def _check_input_stat(
    path: str, st: os.stat_result, expected: str, limit: int, error: type[InputError]
) -> None:
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{path}: is a directory, expected {expected}")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: is {_kind(st.st_mode)}, not a regular file; expected {expected}")
    if st.st_size > limit:
        raise error(_too_large(path, limit))


def read_input_text(
    path: str | os.PathLike[str], expected: str, limit: int = MAX_INPUT_BYTES
) -> str:
    """The UTF-8 text of an input file (a BOM is accepted).

    InputError, one line naming the file (and line), for everything
    `read_input_bytes` refuses, NUL bytes or non-UTF-8 bytes; `expected` names
    what the file should be, e.g. "a UTF-8 CSV text file".
    """
    raw = read_input_bytes(path, expected, limit)
    path = Path(path)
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


# ------------------------------------------------------------------ structured inputs
MAX_NESTING = 32
"""Deepest nesting of arrays and tables accepted in a TOML or JSON input file."""


def _too_deep(source: str, limit: int) -> str:
    return f"{source}: nested too deeply (more than {limit} levels of arrays or tables)"


def check_nesting(obj: object, source: str, limit: int = MAX_NESTING) -> None:
    """InputError (one line naming `source`) if lists/dicts in `obj` nest deeper than
    `limit` levels; iterative, so any depth is measured without recursion, and shared
    nodes (YAML aliases, cycles) are visited at most once per depth."""
    stack = [(obj, 1)]
    deepest: dict[int, int] = {}  # id of a container -> deepest level it was seen at
    while stack:
        value, depth = stack.pop()
        children: Iterable[Any]
        if isinstance(value, dict):
            children = value.values()
        elif isinstance(value, list | tuple):
            children = value
        else:
            continue
        if depth > limit:
            raise InputError(_too_deep(source, limit))
        if deepest.get(id(value), 0) >= depth:
            continue  # a shared node (YAML alias) seen at this depth or deeper: done
        deepest[id(value)] = depth
        stack.extend((child, depth + 1) for child in children)


_TOML_LINE = re.compile(r"\s*\(at line (\d+), column (\d+)\)|\s*\(at end of document\)")


def parse_toml(text: str, source: str, limit: int = MAX_NESTING) -> dict[str, Any]:
    """The TOML document `text` as a dict; InputError naming `source` (and the line)
    for malformed TOML or nesting deeper than `limit` (`check_nesting`)."""
    try:
        obj = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        match = _TOML_LINE.search(msg)
        reason = shorten(_TOML_LINE.sub("", msg).strip() or "syntax error", 120)
        where = ""
        if match:
            where = f"line {match.group(1)}: " if match.group(1) else "end of file: "
        raise InputError(f"{source}: {where}not valid TOML ({reason})") from None
    except RecursionError:
        raise InputError(_too_deep(source, limit)) from None
    except ValueError as exc:  # an integer of more than 4300 digits (int's str limit)
        raise InputError(f"{source}: not a usable TOML number ({shorten(str(exc), 120)})") from None
    check_nesting(obj, source, limit)
    return obj


def read_input_toml(
    path: str | os.PathLike[str], expected: str, limit: int = MAX_INPUT_BYTES
) -> dict[str, Any]:
    """`parse_toml` of the input file `path` read by `read_input_text` (regular file,
    size cap, UTF-8); `expected` names what the file should be."""
    return parse_toml(read_input_text(path, expected, limit), os.fspath(path))
