"""Output files that are either complete or absent (a leaf module).

Two guarantees, used by :meth:`DMDcModel.save <dmdctrl.DMDcModel.save>`,
:func:`~dmdctrl.write_case_study` and the command line:

- :func:`write_file_atomically` writes a temporary file in the target's own
  directory, flushes and fsyncs it and renames it over the target
  (``os.replace``): a reader, a crash or a full disk sees the old file or the
  new one, never a fragment.  A symbolic link at the target is replaced, not
  followed.
- :func:`write_directory_atomically` builds a whole directory of outputs in a
  temporary sibling, writes its manifest last and swaps it in: an
  interrupted run leaves the previous directory untouched (and a hidden
  ``.NAME.partial-*`` sibling, removed by the next write), a finished one
  leaves exactly the files it wrote.

Files inside a new directory are created with ``O_CREAT | O_EXCL |
O_NOFOLLOW``, so no planted link is ever written through, and every name is
checked to be a plain file name (no ``/``, no ``..``).

A process killed mid-write (SIGKILL, power loss) cannot remove its
temporary sibling.  Every temporary name carries the writer's host and
process id (``.NAME.HOST-PID.*.partial``, ``.NAME.partial-HOST-PID-*``,
``.NAME.old-HOST-PID-*``), and the next write to the same target removes
the siblings whose writer was on this host and no longer runs
(:func:`remove_stale_siblings`); those of live processes or other hosts
are left alone.
"""

import contextlib
import json
import os
import pathlib
import re
import shutil
import socket
import tempfile

#: Written last into an output directory; lists the files of one complete run.
MANIFEST_NAME = "manifest.json"


def _host_tag():
    """This host's name reduced to ``[A-Za-z0-9_]`` (no ``-``: it ends the tag)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"


def _writer_tag():
    """``HOST-PID`` of this process, put into every temporary name."""
    return f"{_host_tag()}-{os.getpid()}"


def _process_is_gone(pid):
    """True when no process `pid` runs on this host (POSIX)."""
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OSError):
        return False        # alive under another user, or cannot tell
    return False


def remove_stale_siblings(directory, name):
    """Remove the temporaries of `name` in `directory` whose writer is gone.

    Only names of this module's patterns, written on this host by a process
    that no longer runs; a link is removed itself, never followed.  A
    no-op on Windows (no cheap liveness test).  Returns the removed names.
    """
    if os.name == "nt":
        return []
    host = _host_tag()
    pattern = re.compile(
        rf"\.{re.escape(name)}\.(?:partial-|old-)?{re.escape(host)}-(\d+)[.-]")
    removed = []
    try:
        entries = os.listdir(directory)
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry)
        if match is None or not _process_is_gone(int(match.group(1))):
            continue
        path = os.path.join(directory, entry)
        with contextlib.suppress(OSError):
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path)
            else:
                os.unlink(path)
            removed.append(entry)
    return removed


def _fsync_directory(directory):
    """Make a rename inside `directory` durable (best effort: not on Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_synced(handle, write):
    """``write(handle)``, then flush and fsync: the bytes are on disk before any rename."""
    with handle:
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())


def write_file_atomically(path, write):
    """Call ``write(binary_file)`` and move the result to `path` in one rename.

    Parameters
    ----------
    path : str or path-like
        Target file.  Must not be an existing directory.
    write : callable
        Receives a binary file object opened on a temporary file next to
        `path`.

    Returns
    -------
    pathlib.Path
        `path`.
    """
    path = pathlib.Path(os.path.abspath(os.fspath(path)))
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"path {str(path)!r} is a directory, not a file")
    remove_stale_siblings(path.parent, path.name)
    # mkstemp opens with O_CREAT | O_EXCL: a fresh file, never a planted link.
    fd, temporary = tempfile.mkstemp(dir=path.parent,
                                     prefix=f".{path.name}.{_writer_tag()}.",
                                     suffix=".partial")
    try:
        _write_synced(os.fdopen(fd, "wb"), write)
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    _fsync_directory(path.parent)
    return path


def _umask():
    # os.umask can only be read by setting it; restore it at once.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def safe_file_name(name):
    """Return `name` if it is a plain file name, else raise ``ValueError``.

    A plain name has no directory part, is not ``.`` or ``..`` and is not
    empty: joined to an output directory it cannot leave it.
    """
    name = str(name)
    if (not name or name in (".", "..") or "/" in name or os.sep in name
            or (os.altsep and os.altsep in name) or "\0" in name):
        raise ValueError(f"output name {name!r} is not a plain file name")
    return name


def _create_new_file(directory, name):
    """A new binary file ``directory/name``; fails on any existing entry or link."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(os.path.join(directory, safe_file_name(name)), flags, 0o666)
    return os.fdopen(fd, "wb")


def check_output_directory(out):
    """Validate an output directory before any work is done.

    Returns the absolute target path (symbolic links in it not resolved).
    Raises ``ValueError`` when `out` is empty, is a symbolic link, is not a
    directory, or is a non-empty directory this module did not write (so a
    swap would delete foreign files), and ``OSError`` when its parent cannot
    take new entries.
    """
    if not os.fspath(out):
        raise ValueError("out must name a directory, got ''")
    target = pathlib.Path(os.path.abspath(os.fspath(out)))
    if target.is_symlink():
        raise ValueError(f"out {str(target)!r} is a symbolic link; outputs are "
                         "never written through links")
    if target.exists():
        if not target.is_dir():
            raise ValueError(f"out {str(target)!r} exists and is not a directory")
        foreign = sorted(set(os.listdir(target)) - _manifest_names(target))
        if foreign:
            raise ValueError(
                f"out {str(target)!r} holds files that no finished run wrote "
                f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''});"
                " it would be replaced as a whole: choose a new or empty "
                "directory, or remove them")
    target.parent.mkdir(parents=True, exist_ok=True)
    # A real probe (os.access says yes to root on a read-only file system);
    # mkdir never follows a link.
    os.rmdir(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.probe-"))
    return target


def _manifest_names(directory):
    """Names listed by the manifest of `directory` (and the manifest itself)."""
    manifest = os.path.join(directory, MANIFEST_NAME)
    if os.path.islink(manifest) or not os.path.isfile(manifest):
        return set()
    try:
        with open(manifest, encoding="utf-8") as handle:
            files = json.load(handle)["files"]
        return {safe_file_name(entry["name"]) for entry in files} | {MANIFEST_NAME}
    except (OSError, ValueError, KeyError, TypeError):
        return set()


def write_directory_atomically(out, items, description=None):
    """Write every ``(name, write)`` of `items` into a new `out`, then swap it in.

    Parameters
    ----------
    out : str or path-like
        Target directory: new, empty, or written by an earlier call (its
        files are then all replaced; see :func:`check_output_directory`).
    items : iterable of (str, callable)
        Plain file names and writers ``write(binary_file)``; consumed while
        writing, so figures can be drawn one at a time.
    description : dict, optional
        Extra JSON-ready entries of the manifest.

    Returns
    -------
    list of pathlib.Path
        The files in `out`, in writing order, the manifest last.
    """
    target = check_output_directory(out)
    # A replaced directory keeps its permissions; a new one gets the umask's.
    mode = (target.stat().st_mode & 0o7777 if target.is_dir()
            else 0o777 & ~_umask())
    remove_stale_siblings(target.parent, target.name)
    staging = tempfile.mkdtemp(dir=target.parent,
                               prefix=f".{target.name}.partial-{_writer_tag()}-")
    try:
        names = []
        for name, write in items:
            if name in names or name == MANIFEST_NAME:
                raise ValueError(f"output name {name!r} is written twice")
            _write_synced(_create_new_file(staging, name), write)
            names.append(name)
        manifest = {"files": [{"name": name,
                               "bytes": os.path.getsize(os.path.join(staging, name))}
                              for name in names], **(description or {})}
        text = json.dumps(manifest, indent=2).encode("utf-8")
        _write_synced(_create_new_file(staging, MANIFEST_NAME),
                      lambda handle: handle.write(text))
        names.append(MANIFEST_NAME)
        os.chmod(staging, mode)
        _fsync_directory(staging)
        _swap_in(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return [target / name for name in names]


def _swap_in(staging, target):
    """Replace directory `target` (if any) by `staging` with two renames."""
    if not os.path.lexists(target):
        os.rename(staging, target)
        _fsync_directory(target.parent)
        return
    # Re-check just before the swap: the directory may have changed during
    # a long run (the check at the start guards the common case early).
    check_output_directory(target)
    retired = tempfile.mkdtemp(dir=target.parent,
                               prefix=f".{target.name}.old-{_writer_tag()}-")
    os.rmdir(retired)
    os.rename(target, retired)
    try:
        os.rename(staging, target)
    except BaseException:
        os.rename(retired, target)
        raise
    _fsync_directory(target.parent)
    # rmtree removes links, never their targets.
    shutil.rmtree(retired, ignore_errors=True)
