"""Atomic writes: a file or a directory appears complete or not at all.

Every file and run directory mgap-jax writes goes through :func:`write_file_atomically` or
:func:`write_atomically`: the content is written into a staging entry beside the target and
renamed into place at the end, so an interrupted run leaves no half-written file or directory.

Staging names carry their owner: ``.NAME.HOST-PID.XXXXXXXX`` (a directory, or a file ending in
``.tmp``), so that a later write of the same target removes what a killed writer left
(:func:`remove_stale`) without touching a live one. What is written follows the umask, as any
other tool's output does (``0o777 & ~umask`` for directories, ``0o666 & ~umask`` for files).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def check_target(directory: Path, force: bool) -> None:
    """Refuse an output directory that exists and is not empty, unless ``force``."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise FileExistsError(f"--out: {directory} exists and is not a directory")
    if directory.is_dir() and any(directory.iterdir()) and not force:
        raise FileExistsError(
            f"--out: {directory} exists and is not empty (use --force to replace it)"
        )


def check_writable(path: str | Path, flag: str = "--out") -> None:
    """Refuse, before any work, an output ``path`` that cannot be written: create and remove a
    probe directory in its nearest existing parent (where the staging directory will go).

    Raises:
      FileExistsError: one line naming ``flag``: a parent is a file, or the parent cannot be
        written (a read-only file system, ``/proc``, no permission).
    """
    path = Path(path)
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise FileExistsError(f"{flag}: cannot write {path}: {parent} is not a directory")
    try:
        probe = tempfile.mkdtemp(prefix=".mgap-probe.", dir=parent)
        os.rmdir(probe)
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise FileExistsError(f"{flag}: cannot write {path} ({parent}: {reason})") from None


# --------------------------------------------------------------------------- staging, modes

#: Staging entries of another host's processes are taken as abandoned only when untouched for
#: this long (their owner cannot be asked).
STALE_SECONDS = 24 * 3600
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:32] or "host"


def staging_prefix(name: str) -> str:
    """The prefix of this process's staging entries for the target ``name``:
    ``.NAME.HOST-PID.`` (``tempfile.mkdtemp``/``mkstemp`` add 8 random characters)."""
    return f".{name}.{_HOST}-{os.getpid()}."


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _stale(entry: Path, owner: str) -> bool:
    """Whether a staging entry was abandoned: written by a process of this host that has
    ended, or (another host's) untouched for :data:`STALE_SECONDS`."""
    host, _, pid = owner.rpartition("-")
    if host == _HOST:
        return int(pid) != os.getpid() and not _alive(int(pid))
    try:
        age = time.time() - entry.lstat().st_mtime
    except OSError:
        return False
    return age > STALE_SECONDS


def remove_stale(parent: str | Path, name: str) -> list[Path]:
    """Remove the staging entries that killed writers of the target ``parent / name`` left:
    ``.NAME.HOST-PID.XXXXXXXX`` (a staging directory), ``.NAME.old.HOST-PID.XXXXXXXX`` (the
    previous directory being replaced) and ``.NAME.HOST-PID.XXXXXXXX.tmp`` (a file). An entry
    is removed when its owner is a process of this host that has ended (a live process, or a
    new one under the same pid, keeps it), or, another host's, when it was untouched for
    :data:`STALE_SECONDS`. Names without ``HOST-PID`` (written before owners were recorded, or
    the user's own) are never touched. A previous directory whose replacement never arrived
    (the kill fell between the two renames) is put back at the target. Returns what was
    removed or restored."""
    parent = Path(parent)
    owner = r"(?P<owner>[A-Za-z0-9_]+-[0-9]+)\."
    pattern = re.compile(rf"\.{re.escape(name)}\.(?P<old>old\.)?{owner}[A-Za-z0-9_]{{8}}"
                         r"(?P<tmp>\.tmp)?")
    done = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return done
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or not _stale(entry, match.group("owner")):
            continue
        target = parent / name
        try:
            if match.group("tmp"):
                if entry.is_file() and not entry.is_symlink():
                    entry.unlink()
                    done.append(entry)
                continue
            if not entry.is_dir() or entry.is_symlink():
                continue
            previous = entry / "previous"
            if (match.group("old") and [p.name for p in entry.iterdir()] == ["previous"]
                    and not target.exists() and not target.is_symlink()):
                os.replace(previous, target)  # the only copy of the previous run
            shutil.rmtree(entry)
            done.append(entry)
        except OSError:
            continue  # another process's, or not ours to remove: leave it
    return done


def umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def apply_umask(path: str | Path) -> None:
    """Give ``path`` and, for a directory, everything under it the modes a plain ``mkdir`` and
    ``open`` would have: ``0o777 & ~umask`` and ``0o666 & ~umask`` (the temporary directory's
    0o700 and a temporary file's 0o600 would otherwise survive the rename)."""
    mask = umask()
    path = Path(path)
    if not path.is_dir():
        os.chmod(path, 0o666 & ~mask)
        return
    for root, _dirs, files in os.walk(path):
        os.chmod(root, 0o777 & ~mask)
        for name in files:
            file = Path(root) / name
            if not file.is_symlink():
                os.chmod(file, 0o666 & ~mask)


def write_file_atomically(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file renamed into place, with the
    umask's mode; stale temporary files of ``path`` (killed writers') are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path.parent, path.name)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=staging_prefix(path.name),
                                     suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w") as stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def write_atomically(directory: Path, fill, force: bool = False) -> Path:
    """Create ``directory`` by ``fill(temporary_directory)``, then rename it into place.

    Nothing appears at ``directory`` unless ``fill`` returns; an existing directory is replaced
    only with ``force`` and only after the new one is complete. Staging directories that killed
    writers of the same target left are removed first (:func:`remove_stale`), and the directory
    and its files get the umask's modes (:func:`apply_umask`) before the rename.
    """
    directory = Path(directory).resolve()
    remove_stale(directory.parent, directory.name)
    check_target(directory, force)
    directory.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=staging_prefix(directory.name), dir=directory.parent))
    try:
        fill(staging)
        apply_umask(staging)
        if directory.exists():
            old = Path(tempfile.mkdtemp(prefix=staging_prefix(f"{directory.name}.old"),
                                        dir=directory.parent))
            os.replace(directory, old / "previous")
            os.replace(staging, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, directory)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return directory


def _json_default(value):
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def dumps_json(data: Any) -> str:
    """JSON as every summary is written: indented, NumPy scalars and arrays as numbers/lists,
    NaN kept (``NaN``), one trailing newline."""
    return json.dumps(data, indent=2, default=_json_default, allow_nan=True) + "\n"


def write_json_atomically(path: str | Path, data: Any) -> Path:
    """:func:`dumps_json` of ``data`` written to ``path`` by :func:`write_file_atomically`."""
    return write_file_atomically(path, dumps_json(data))
