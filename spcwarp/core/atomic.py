"""Safe outputs: checked paths, exclusive locks, unique temporaries and an all-or-nothing final rename.

Every command that writes follows the same discipline (``docs/cli.md`` states it for users):

* An output path is checked before any long work starts (:func:`check_output`): it must not be empty,
  a symbolic link, equal to an input, or under a parent that is a file; an existing output is replaced
  only with ``overwrite=True``. A folder output is additionally never ``.``, the working directory or
  an ancestor of it, a folder that holds an input or an ancestor of one, and an existing non-empty
  folder is replaced only when it carries the command's own *marker* (a JSON file whose ``format``
  field names the same kind of output).
* Work is written to a uniquely named temporary beside the target (``.NAME.XXXXXXXX.spcwarp-tmp.EXT``
  for files, ``.NAME.XXXXXXXX.spcwarp-partial`` for folders) while an exclusive lock
  (``.NAME.spcwarp-lock``, :class:`OutputLock`) is held; a second process on the same output is
  refused with one line.
* The final rename happens only when the caller says the request is complete (for folders: every
  file named in ``expect`` exists); on any error, SIGINT or SIGTERM (see :func:`install_signal_handlers`)
  the temporary is deleted. Stray temporaries that a SIGKILL left behind are deleted by the next run
  on the same output, under its lock.

:func:`atomic_path` is the low-level primitive (temporary + rename, no checks, no lock) that the file
writers in :mod:`spcwarp` use for each file they write, also inside a locked output folder.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import secrets
import shutil
import signal
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from spcwarp.core.errors import Interrupted, OutputError

TEMP_TAG = ".spcwarp-tmp"
"""Marks temporary files: ``.NAME.<random>.spcwarp-tmp.EXT``."""
PARTIAL_TAG = ".spcwarp-partial"
"""Marks temporary folders: ``.NAME.<random>.spcwarp-partial``."""
LOCK_TAG = ".spcwarp-lock"
"""Marks lock files: ``.NAME.spcwarp-lock``."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def is_temporary(name: str) -> bool:
    """True for a file or folder name that spcwarp uses for work in progress (temporaries, locks).

    Examples
    --------
    >>> from spcwarp.core.atomic import is_temporary
    >>> is_temporary(".out.usda.1a2b3c4d.spcwarp-tmp.usda"), is_temporary("out.usda")
    (True, False)
    """
    return name.startswith(".") and (TEMP_TAG in name or PARTIAL_TAG in name or name.endswith(LOCK_TAG))


def remove_stray_temporaries(folder: str | os.PathLike, *, stem: str | None = None) -> list[str]:
    """Delete spcwarp temporaries (files and folders) in ``folder``; returns the names removed.

    Parameters
    ----------
    folder : path
        Folder to clean (not recursive).
    stem : str, optional
        Only temporaries of this output name (``.STEM.*``); default all spcwarp temporaries.
        Lock files are never removed here (their owner removes them).
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    own = None
    if stem is not None:  # exactly this output's temporaries: .STEM.<8 hex>.spcwarp-tmp... / -partial
        own = re.compile(
            rf"^\.{re.escape(stem)}\.[0-9a-f]{{8}}({re.escape(TEMP_TAG)}|{re.escape(PARTIAL_TAG)})"
        )
    for entry in folder.iterdir():
        name = entry.name
        if not (name.startswith(".") and (TEMP_TAG in name or PARTIAL_TAG in name)):
            continue
        if own is not None and not own.match(name):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
        removed.append(name)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a unique temporary path beside ``path``; on success rename it onto ``path``, else delete it.

    The temporary name keeps the final suffix, so writers that pick a format from the extension
    (OpenImageIO, trimesh, USD) still work. No checks and no lock: commands wrap their outputs in
    :func:`output_file` or :func:`output_directory`, which do both.

    Parameters
    ----------
    path : path
        The file to write.

    Yields
    ------
    Path
        The temporary to write to (it does not exist yet).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.atomic import atomic_path
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "table.csv") as tmp:
    ...     _ = tmp.write_text("x,y,z\\n")
    ...     tmp.suffix, (folder / "table.csv").exists()  # nothing at the final name yet
    ('.csv', False)
    >>> [p.name for p in folder.iterdir()]
    ['table.csv']
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{TEMP_TAG}{path.suffix}"
    try:
        yield tmp
        check_not_interrupted()
        if tmp.exists():
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_path`).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.atomic import write_text
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "notes" / "a.txt"  # missing folders are made
    >>> write_text(path, "hello")
    >>> path.read_text()
    'hello'
    """
    with atomic_path(path) as tmp:
        tmp.write_text(text)


# ---------------------------------------------------------------------------------------------------
# checks


def _abs(path: str | os.PathLike) -> Path:
    """Absolute, normalised path without resolving the last component's link."""
    return Path(os.path.abspath(os.fspath(path)))


def _real(path: str | os.PathLike) -> Path:
    return Path(os.path.realpath(os.fspath(path)))


def _is_within(child: Path, parent: Path) -> bool:
    try:
        child.relative_to(parent)
    except ValueError:
        return False
    return True


def read_marker(folder: str | os.PathLike, marker: str) -> str | None:
    """The ``format`` field of the JSON marker file ``folder/marker``, or None when it has none."""
    try:
        data = json.loads((Path(folder) / marker).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    fmt = data.get("format") if isinstance(data, dict) else None
    return fmt if isinstance(fmt, str) else None


def check_output(
    path: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike] = (),
    overwrite: bool = False,
    directory: bool = False,
    marker: str | None = None,
    kind: str | None = None,
    option: str = "--out",
    resume: bool = False,
) -> Path:
    """Check an output path before any work is done; returns it as an absolute path.

    Parameters
    ----------
    path : path
        The output (file, or folder when ``directory``).
    inputs : iterable of paths, keyword-only
        The command's input files and folders: the output may not be any of them (nor, for a folder,
        hold one).
    overwrite : bool, keyword-only
        Whether an existing output may be replaced.
    directory : bool, keyword-only
        The output is a folder.
    marker, kind : str, keyword-only
        For folders: the marker file name and the ``format`` it must carry for an existing non-empty
        folder to be replaced (or resumed).
    option : str, keyword-only
        How the user named the path (for messages).
    resume : bool, keyword-only
        An existing folder carrying the marker may be continued without ``overwrite``.

    Raises
    ------
    OutputError
        With one line naming the path and the rule it breaks.
    """
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise OutputError(f"{option}: empty output path")
    out = _abs(text)
    shown = text
    if os.path.islink(out):
        raise OutputError(f"{shown}: is a symbolic link; spcwarp does not write through links ({option})")
    parent = out.parent
    probe = parent
    while not probe.exists():
        if os.path.islink(probe):  # dangling link in the parent chain
            raise OutputError(f"{shown}: parent {probe} is a broken symbolic link ({option})")
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{shown}: cannot create it, {probe} is not a folder ({option})")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{shown}: folder {probe} is not writable ({option})")
    real_out = _real(out)
    for inp in inputs:
        if inp is None or not os.fspath(inp):
            continue
        ri = _real(inp)
        if ri == real_out:
            raise OutputError(f"{shown}: is also an input; choose another output path ({option})")
        if directory and _is_within(ri, real_out):
            raise OutputError(
                f"{shown}: holds the input {os.fspath(inp)}; choose a folder of its own ({option})"
            )
    if directory:
        cwd = _real(os.getcwd())
        if _is_within(cwd, real_out):
            raise OutputError(
                f"{shown}: is the working directory or one of its ancestors; choose a new folder ({option})"
            )
        if real_out == Path(real_out.anchor) or real_out == _real(Path.home()):
            raise OutputError(f"{shown}: refusing to use a root or home folder as output ({option})")
        if out.exists():
            if not out.is_dir():
                raise OutputError(f"{shown}: exists and is not a folder ({option})")
            if any(out.iterdir()):
                own = marker is not None and read_marker(out, marker) == kind
                if not own:
                    raise OutputError(
                        f"{shown}: folder exists and is not a {kind or 'spcwarp'} output "
                        f"(no {marker or 'marker'} of that kind); spcwarp replaces only its own outputs, "
                        f"choose a new folder ({option})"
                    )
                if not (overwrite or resume):
                    hint = " or --resume to continue it" if kind == "spcwarp-campaign" else ""
                    raise OutputError(f"{shown}: exists; use --overwrite to replace it{hint} ({option})")
    else:
        if out.exists():
            if out.is_dir():
                raise OutputError(f"{shown}: is a folder; give a file name ({option})")
            if not overwrite:
                raise OutputError(f"{shown}: exists; use --overwrite to replace it ({option})")
    return out


# ---------------------------------------------------------------------------------------------------
# locks


class OutputLock:
    """An exclusive, non-blocking lock on one output path: the file ``.NAME.spcwarp-lock`` beside it.

    The lock is an ``flock`` on that file; it is released (and the file removed) on exit, and by the
    kernel when the process dies, so a SIGKILL never leaves a stale lock, only a stale lock file that
    the next holder reuses and removes.

    Parameters
    ----------
    path : path
        The output to lock.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.target = _abs(path)
        self.path = self.target.parent / f".{self.target.name}{LOCK_TAG}"
        self._fd: int | None = None

    def acquire(self) -> OutputLock:
        """Take the lock or raise :class:`~spcwarp.core.errors.OutputError` when another process holds it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    holder = ""
                    with contextlib.suppress(OSError, ValueError):
                        holder = f" (process {int(self.path.read_text().strip())})"
                    raise OutputError(
                        f"{self.target}: another spcwarp process is writing this output{holder}; "
                        "wait for it to finish"
                    ) from None
                raise
            # the file may have been unlinked by its previous holder between our open and flock
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return self
            os.close(fd)
        raise OutputError(f"{self.target}: could not take the output lock {self.path}")

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


# ---------------------------------------------------------------------------------------------------
# outputs


@contextlib.contextmanager
def output_file(
    path: str | os.PathLike,
    *,
    inputs: Iterable[str | os.PathLike] = (),
    overwrite: bool = False,
    option: str = "--out",
) -> Iterator[Path]:
    """Checked, locked, all-or-nothing output of one file.

    Enter this before the long work: the path is checked (:func:`check_output`) and locked at once.
    The body writes the temporary it yields; on normal exit it is renamed onto ``path`` (the body must
    have created it), on any exception (SIGINT/SIGTERM included) it is deleted.

    Parameters
    ----------
    path : path
        The output file.
    inputs : iterable of paths, keyword-only
        Input files the output must not equal.
    overwrite : bool, keyword-only
        Replace an existing file.
    option : str, keyword-only
        How the user named the path (for messages).

    Yields
    ------
    Path
        The temporary to write (same folder and suffix as ``path``).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with output_file(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    out = check_output(path, inputs=inputs, overwrite=overwrite, option=option)
    with OutputLock(out):
        remove_stray_temporaries(out.parent, stem=out.name)
        # re-check under the lock: another process may have finished the same output meanwhile
        check_output(path, inputs=inputs, overwrite=overwrite, option=option)
        with atomic_path(out) as tmp:
            yield tmp
            if not tmp.exists():
                raise RuntimeError(f"internal error: {out} was not written")


@contextlib.contextmanager
def output_directory(
    path: str | os.PathLike,
    *,
    kind: str,
    marker: str,
    inputs: Iterable[str | os.PathLike] = (),
    overwrite: bool = False,
    expect: Sequence[str] | None = None,
    option: str = "--out",
) -> Iterator[Path]:
    """Checked, locked, all-or-nothing output of one folder.

    The body fills the temporary folder it yields and must write ``marker`` (a JSON object whose
    ``format`` is ``kind``) in it. On normal exit every name in ``expect`` (and the marker) must exist,
    else nothing is renamed and a :class:`RuntimeError` (a bug) is raised; then an earlier output of
    the same kind is removed (only with ``overwrite``; links inside it are not followed) and the folder
    renamed into place. On any exception the temporary folder is deleted.

    Parameters
    ----------
    path : path
        The output folder.
    kind : str, keyword-only
        The ``format`` value of this command's marker.
    marker : str, keyword-only
        The marker file name inside the folder (``summary.json``, ``manifest.json``...).
    inputs : iterable of paths, keyword-only
        Inputs that the output may not equal or hold.
    overwrite : bool, keyword-only
        Replace an existing output of the same kind.
    expect : sequence of str, optional, keyword-only
        File names the finished folder must contain.
    option : str, keyword-only
        How the user named the path (for messages).

    Yields
    ------
    Path
        The temporary folder.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from spcwarp.core.atomic import output_directory
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "result"
    >>> with output_directory(out, kind="example", marker="summary.json", expect=["a.txt"]) as tmp:
    ...     _ = (tmp / "a.txt").write_text("a")
    ...     _ = (tmp / "summary.json").write_text(json.dumps({"format": "example"}))
    >>> sorted(p.name for p in out.iterdir())
    ['a.txt', 'summary.json']
    """
    inputs = list(inputs)
    kw = dict(inputs=inputs, overwrite=overwrite, directory=True, marker=marker, kind=kind, option=option)
    out = check_output(path, **kw)
    with OutputLock(out):
        remove_stray_temporaries(out.parent, stem=out.name)
        check_output(path, **kw)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.parent / f".{out.name}.{secrets.token_hex(4)}{PARTIAL_TAG}"
        tmp.mkdir()
        try:
            yield tmp
            missing = [n for n in [*(expect or []), marker] if not (tmp / n).exists()]
            if missing:
                raise RuntimeError(f"internal error: {out} incomplete, missing {', '.join(missing)}")
            if read_marker(tmp, marker) != kind:
                raise RuntimeError(f"internal error: {tmp / marker} does not carry format {kind!r}")
            remove_stray_temporaries(tmp)
            os.chmod(tmp, 0o777 & ~_umask())
            replace_directory(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def replace_directory(src: Path, dst: Path) -> None:
    """Move folder ``src`` onto ``dst``; an existing ``dst`` (already checked to be ours) is removed.

    ``dst`` is first renamed aside, then ``src`` into place, then the old one deleted, so ``dst`` is
    never missing its contents half-way: it is the old output or the new one. Links inside the old
    output are removed, never followed.
    """
    check_not_interrupted()
    if dst.exists() or os.path.islink(dst):
        if os.path.islink(dst) or not dst.is_dir():
            raise OutputError(f"{dst}: not a folder; refusing to replace it")
        old = dst.parent / f".{dst.name}.{secrets.token_hex(4)}{PARTIAL_TAG}"
        os.replace(dst, old)
        os.replace(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)


# ---------------------------------------------------------------------------------------------------
# signals


_signalled: int | None = None
"""The first SIGINT/SIGTERM received (None: none). Kept even when foreign code swallowed the exception."""


def check_partial_folder(
    part: str | os.PathLike,
    *,
    out: str | os.PathLike,
    state_name: str,
    state_format: str,
    what: str,
    verb: str,
) -> None:
    """Refuse a resumable partial folder that spcwarp did not make: a link, a file, or a non-empty folder
    whose ``state_name`` marker is not ``state_format``.

    Parameters
    ----------
    part : path of the partial folder (``.NAME.partial`` beside the output)
    out : the output the user asked for (named in the message)
    state_name, state_format : the state file of the command and the ``format`` it must carry
    what : what the command's partial folder is called in messages ("render", "dataset")
    verb : the command's verb in messages ("render", "write")

    Raises
    ------
    OutputError
        One line naming ``part`` and what to do.
    """
    part = Path(part)
    if os.path.islink(part):
        raise OutputError(f"{part}: is a symbolic link; spcwarp does not {verb} through links (--out {out})")
    if not part.exists():
        return
    if not part.is_dir():
        raise OutputError(f"{part}: exists and is not a folder; move it away to {verb} --out {out}")
    if any(part.iterdir()) and read_marker(part, state_name) != state_format:
        raise OutputError(
            f"{part}: exists and is not a spcwarp partial {what} (no {state_name}); move it away "
            f"to {verb} --out {out}"
        )


def check_not_interrupted() -> None:
    """Raise :class:`~spcwarp.core.errors.Interrupted` when a signal arrived earlier, even if some library
    (USD's C++ loaders, say) caught the exception it raised: no output is renamed into place after one."""
    if _signalled is not None:
        raise Interrupted(_signalled)


def _raise_interrupted(signum: int, frame: object) -> None:
    global _signalled
    if _signalled is None:
        _signalled = signum
    # ignore further SIGINT/SIGTERM while the clean-up triggered by this one runs
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """Make SIGINT and SIGTERM raise :class:`~spcwarp.core.errors.Interrupted` in the main thread.

    The exception unwinds through every ``with output_*`` block, which deletes its temporaries and
    releases its lock, exactly as for an ordinary error. The CLI installs this in ``main()``.
    """
    signal.signal(signal.SIGINT, _raise_interrupted)
    signal.signal(signal.SIGTERM, _raise_interrupted)
