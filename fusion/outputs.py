"""Output files that never clobber an input and never end half-written.

Every command that writes a file goes through here:

- :func:`refuse_clobber` compares each output path with each input path of the same
  command before anything is opened for writing, and refuses (an
  :class:`~fusion.errors.InputError`, exit 2) an output that is an input: the same path
  after symbolic links and ``..`` are resolved, or another name of the same file (a hard
  link, a bind mount). Two outputs that are one file are refused too.
- :func:`safe_outputs` hands out, for each output, a temporary path beside it (same
  folder, so the final rename is atomic; same name at the end, so a ``.gz`` or ``.mcap``
  suffix still tells the writer the format) and renames each into place only when the
  whole command succeeded. A crash, an exception or Ctrl-C leaves the previous file as it
  was and removes the temporary one.

``-`` (standard output) and None (an output not asked for) pass through untouched.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType

from fusion.errors import InputError

__all__ = [
    "SafeOutputs",
    "quiet_broken_pipe",
    "refuse_clobber",
    "safe_outputs",
    "same_file",
    "silence_stdout",
]

PathLike = str | Path


def _real(path: PathLike) -> str:
    return os.path.realpath(os.path.abspath(os.fspath(path)))


def same_file(a: PathLike, b: PathLike) -> bool:
    """True when ``a`` and ``b`` name one file: equal after resolving symbolic links and
    ``..``, or, when both exist, the same device and inode (hard links)."""
    if _real(a) == _real(b):
        return True
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _is_file_arg(path: PathLike | None) -> bool:
    return path is not None and os.fspath(path) not in ("", "-")


def refuse_clobber(outputs: Mapping[str, PathLike | None],
                   inputs: Mapping[str, PathLike | None]) -> None:
    """Refuse an output that is one of the inputs, or another output.

    Parameters
    ----------
    outputs : mapping
        ``option -> path`` of every file the command writes (``--out``, ``--trace``...).
    inputs : mapping
        ``option -> path`` of every file it reads (``--map``, ``--log``...).

    Raises
    ------
    InputError
        ``OUT:0:0: (file): --out is the same file as --log (IN): refusing to write over
        an input``, before anything is written.
    """
    outs = [(k, v) for k, v in outputs.items() if _is_file_arg(v)]
    ins = [(k, v) for k, v in inputs.items() if _is_file_arg(v)]
    for i, (oname, opath) in enumerate(outs):
        assert opath is not None
        for iname, ipath in ins:
            assert ipath is not None
            if same_file(opath, ipath):
                raise InputError.single(
                    os.fspath(opath), 0, 0, "(file)",
                    f"{oname} is the same file as {iname} ({os.fspath(ipath)}): refusing to "
                    "write over an input")
        for oname2, opath2 in outs[:i]:
            assert opath2 is not None
            if same_file(opath, opath2):
                raise InputError.single(
                    os.fspath(opath), 0, 0, "(file)",
                    f"{oname} is the same file as {oname2}: each output needs its own file")


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


class SafeOutputs:
    """Temporary paths for a command's outputs, renamed into place by :meth:`commit`.

    Made by :func:`safe_outputs`; index it with an option name (``outs["--out"]``) for
    the path to write. A context manager: leaving the ``with`` block normally commits,
    leaving it by an exception (Ctrl-C included) or after :meth:`discard` removes the
    temporary files, so the previous outputs stay as they were.
    """

    def __init__(self, outputs: Mapping[str, PathLike | None]) -> None:
        self._final: dict[str, str] = {}
        self._temp: dict[str, str] = {}
        self._given = {k: (None if v is None else os.fspath(v)) for k, v in outputs.items()}
        self._done = False
        try:
            for name, path in outputs.items():
                if _is_file_arg(path):
                    assert path is not None
                    self._make(name, path)
        except BaseException:
            self._remove()
            raise

    def _make(self, name: str, path: PathLike) -> None:
        # the final file is the target of a symbolic link, as plain writing would do
        final = Path(_real(path))
        if final.is_dir():
            raise InputError.single(os.fspath(path), 0, 0, "(file)",
                                    "is a directory, not a file")
        try:
            final.parent.mkdir(parents=True, exist_ok=True)  # as writing it would
            fd, temp = tempfile.mkstemp(prefix=".fusion-", suffix="-" + final.name,
                                        dir=final.parent)
        except OSError as exc:
            raise InputError.single(os.fspath(path), 0, 0, "(file)",
                                    f"cannot write: {exc.strerror}") from None
        os.close(fd)
        self._final[name] = str(final)
        self._temp[name] = temp

    def __getitem__(self, name: str) -> str | None:
        """The path to write for output ``name`` (its temporary file; ``-`` and None as
        given)."""
        if name in self._temp:
            return self._temp[name]
        return self._given[name]

    def commit(self) -> None:
        """Rename every temporary file onto its output (keeping an existing output's
        permissions; a new one gets the usual ``0666 & ~umask``)."""
        if self._done:
            return
        self._done = True
        mode = _new_file_mode()
        for name, temp in self._temp.items():
            final = self._final[name]
            try:
                os.chmod(temp, os.stat(final).st_mode & 0o7777)
            except OSError:
                os.chmod(temp, mode)
            os.replace(temp, final)

    def discard(self) -> None:
        """Remove the temporary files; the outputs stay as they were."""
        self._done = True
        self._remove()

    def _remove(self) -> None:
        for temp in self._temp.values():
            with contextlib.suppress(OSError):
                os.unlink(temp)

    def __enter__(self) -> SafeOutputs:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None and not self._done:
            try:
                self.commit()
            finally:
                self._remove()
        else:
            self.discard()


def safe_outputs(outputs: Mapping[str, PathLike | None],
                 inputs: Mapping[str, PathLike | None] | None = None) -> SafeOutputs:
    """Check ``outputs`` against ``inputs`` (:func:`refuse_clobber`), then make their
    temporary files (:class:`SafeOutputs`).

    Examples
    --------
    >>> with safe_outputs({"--out": out}, {"--log": log}) as outs:   # doctest: +SKIP
    ...     write_estimates(outs["--out"])
    """
    refuse_clobber(outputs, inputs or {})
    return SafeOutputs(outputs)


@contextlib.contextmanager
def quiet_broken_pipe() -> Iterator[None]:
    """Print to standard output inside this block; when the reader has gone (``| head``),
    stop quietly: standard output is pointed at ``/dev/null`` (so that the interpreter's
    final flush does not complain) and the command goes on to return its own status."""
    try:
        yield
        sys.stdout.flush()
    except BrokenPipeError:
        silence_stdout()


def silence_stdout() -> None:
    """Point standard output at ``/dev/null`` (after a broken pipe)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the process
