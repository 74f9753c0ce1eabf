"""Output folders: replaced only when they are eetrack's own, never what the user keeps there.

Every folder eetrack writes as a whole (a tracking run's output, a demo, a synthetic or imported
sequence) carries a marker file :data:`MARKER` (JSON: ``{"eetrack": <kind>, "id": <random>,
"files": [...]}``). ``files`` lists every entry (file, folder, link; relative paths) eetrack
wrote there: the folder's content when it was put in place (:func:`seal_folder`), and each file
written into it later, such as an export (:func:`note_written`).
:func:`claim_folder` checks, before any work, that the folder named by ``--out`` can be used:

- absent or empty: it is used;
- otherwise, only with ``overwrite`` and only when it is eetrack's own output and holds nothing
  else: every entry in it is listed by its marker (or by the marker of an output folder inside
  it). A folder holding anything eetrack did not write (a user's notes saved into an earlier
  output) is refused with the first of those entries named; so is an output of an earlier
  eetrack whose marker lists no files (or only its ``report.json``, from before markers), whose
  own files cannot be told from the user's. A folder of anything else is refused whatever the
  flags (the message does not suggest ``--overwrite`` for it);
- never ``.`` (or any folder holding the working folder), the home folder, the file system's
  root, an input (the sequence folder) or a folder holding an input.

The claim takes a lock (``.<name>.lock`` beside the folder, :func:`fcntl.flock`), so a second run
into the same folder refuses while the first runs. The new folder is written under a temporary
name beside the target (:meth:`FolderClaim.new_folder`) and put in place by
:meth:`FolderClaim.put_in_place`, and only if the target is still what was checked (still
absent or empty, or the same earlier output with the same files): an older output is first moved
aside, the new folder renamed into place, and the old one deleted last. If the target changed
during the run (a file saved into it, another output), nothing of it is touched and the new
results stay in the temporary folder, whose name the error gives.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import stat
import tempfile
import uuid
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from eetrack.io.safe_write import WriteError, check_name, public_mode

__all__ = ["MARKER", "FolderClaim", "claim_folder", "foreign_entries", "is_eetrack_output",
           "mark_folder", "note_written", "protected_reason", "replacing_folder",
           "scanned_reason", "seal_folder"]

#: the file that marks a folder as eetrack's own output
MARKER = ".eetrack-output.json"
#: markers of earlier releases per kind: a demo was marked "output"
LEGACY_KINDS = {"demo": ("output",)}


def _json_dict(path: Path, keys: tuple[str, ...]) -> dict | None:
    """The JSON object of the regular file ``path`` when it has ``keys``, else None."""
    if path.is_symlink() or not path.is_file() or path.stat().st_size > 1 << 26:
        return None
    try:
        content = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return content if isinstance(content, dict) and all(k in content for k in keys) else None


def is_eetrack_output(folder: Path) -> bool:
    """Whether ``folder`` is a folder eetrack wrote: its marker, or a tracking run's report."""
    folder = Path(folder)
    return any(_json_dict(folder / name, keys) is not None for name, keys in (
        (MARKER, ("eetrack", "id")), ("report.json", ("method", "configuration"))))


def mark_folder(folder: Path, kind: str) -> None:
    """Write the marker of an eetrack output into the new folder ``folder``."""
    (Path(folder) / MARKER).write_text(json.dumps({"eetrack": kind, "id": uuid.uuid4().hex}))


def _entries(folder: Path) -> list[str]:
    """Every entry below ``folder`` (files, folders, links; links not followed), relative."""
    found = []
    for root, dirs, files in os.walk(folder):
        rel = os.path.relpath(root, folder)
        found += [name if rel == "." else os.path.join(rel, name) for name in dirs + files]
    return sorted(found)


def _write_marker(folder: Path, content: dict) -> None:
    """Replace ``folder``'s marker by ``content`` in one rename."""
    fd, tmp = tempfile.mkstemp(prefix=f"{MARKER}.", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump(content, f)
    os.chmod(tmp, public_mode())
    os.replace(tmp, folder / MARKER)


def seal_folder(folder: Path) -> None:
    """List everything now in the marked folder ``folder`` as eetrack's own (its marker)."""
    folder = Path(folder)
    content = _json_dict(folder / MARKER, ("eetrack", "id"))
    if content is None:
        raise WriteError(f"{folder}: has no eetrack marker to record its files in")
    content["files"] = [p for p in _entries(folder) if p != MARKER]
    _write_marker(folder, content)


def _sealed_marker(folder: Path) -> dict | None:
    """The marker of ``folder`` where it lists the folder's files, else None."""
    content = _json_dict(folder / MARKER, ("eetrack", "id", "files"))
    return content if content is not None and isinstance(content["files"], list) else None


def note_written(path: Path) -> None:
    """Record the file ``path``, just written, as eetrack's in its folder's marker (if sealed).

    Nothing happens where the folder is not an eetrack output listing its files (a file
    exported elsewhere is the user's to keep).
    """
    path = Path(path)
    content = _sealed_marker(path.parent)
    if content is not None and path.name != MARKER and path.name not in content["files"]:
        content["files"] = sorted([*content["files"], path.name])
        _write_marker(path.parent, content)


def foreign_entries(folder: Path) -> list[str] | None:
    """The entries of the output ``folder`` that eetrack did not write; None if it cannot tell.

    An entry is eetrack's when the marker of ``folder``, or of an output folder below it,
    lists it (:func:`seal_folder`, :func:`note_written`). None: ``folder``'s marker lists no
    files (an earlier eetrack's output, or no marker at all).
    """
    folder = Path(folder)
    if _sealed_marker(folder) is None:
        return None
    entries = _entries(folder)
    own = set()
    for sub in ["", *entries]:  # below a file there is no marker: nothing listed
        content = _sealed_marker(folder / sub)
        if content is not None:
            own |= {os.path.join(sub, str(p)) for p in [*content["files"], MARKER]}
    return [p for p in entries if p not in own]


def protected_reason(out: Path, inputs: Iterable[Path] = ()) -> str | None:
    """Why ``out`` must never be replaced, or None.

    ``out`` must not be the working folder or the home folder or the root, nor hold one of them,
    nor be an input or hold one (``inputs``: the sequence folder, the keypoints, ...; those that
    do not exist are left out).
    """
    target = Path(os.path.realpath(out))
    named = {"the working folder": Path.cwd(), "the home folder": Path.home(),
             "the root": Path("/")}
    named.update({f"the input {p}": Path(os.path.realpath(p)) for p in inputs
                  if os.path.lexists(p)})  # a configuration's "none" is no file
    for what, path in named.items():
        path = Path(os.path.realpath(path))
        if path == target:
            return f"it is {what}"
        if path.is_relative_to(target):
            return f"it holds {what}"
    return None


def scanned_reason(out: Path, scanned: Mapping[str, Path]) -> str | None:
    """Why ``out`` cannot lie where it is, or None: inside a folder whose every entry is read.

    ``scanned`` names such folders (a sequence's ``images/``, whose folders are read as cameras,
    and ``videos/``): an output folder in one would be read as an input by the next run.
    """
    where = Path(os.path.realpath(out))
    for what, folder in scanned.items():
        folder = Path(os.path.realpath(folder))
        if where == folder or folder in where.parents:
            return f"inside {what}"
    return None


def _listing(folder: Path) -> tuple | None:
    """What identifies a folder's state: its inode and every name, size and time in it."""
    try:
        st = folder.lstat()
        entries = []
        for root, dirs, files in os.walk(folder):
            for name in sorted(dirs + files):
                s = os.lstat(os.path.join(root, name))
                entries.append((os.path.relpath(os.path.join(root, name), folder), s.st_size,
                                s.st_mtime_ns))
    except OSError:
        return None
    return st.st_dev, st.st_ino, tuple(sorted(entries))


@dataclass(eq=False)
class FolderClaim:
    """A checked output folder, locked until :meth:`release` (see :func:`claim_folder`).

    Attributes
    ----------
    path : Path
        The folder to write.
    state : tuple or None
        What it was when checked (:func:`_listing`), None when it did not exist.
    """

    path: Path
    state: tuple | None
    _lock: int | None = None
    _lock_path: Path | None = None
    _work: list[Path] = field(default_factory=list)

    def new_folder(self, kind: str = "output") -> Path:
        """A new folder beside :attr:`path` to write the output into, marked as ``kind``."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.partial-", dir=self.path.parent))
        work.chmod(public_mode(folder=True))
        self._work.append(work)
        mark_folder(work, kind)
        return work

    def unchanged(self) -> bool:
        """Whether :attr:`path` is still what was checked."""
        if self.state is None:
            return not os.path.lexists(self.path) or (
                self.path.is_dir() and not self.path.is_symlink()
                and not any(self.path.iterdir()))
        return _listing(self.path) == self.state

    def put_in_place(self, work: Path) -> Path:
        """Seal ``work`` and rename it to :attr:`path`, replacing the checked older output.

        :func:`seal_folder` lists ``work``'s entries in its marker; the older output is deleted
        last.

        Raises
        ------
        WriteError
            If :attr:`path` changed since it was checked; ``work`` is kept and named.
        """
        if not self.unchanged():
            self._work.remove(work)  # kept: the new results
            raise WriteError(f"{self.path}: changed during the run (files saved into it, or "
                             f"another run's output); it was left as it is, the new results "
                             f"are in {work}")
        seal_folder(work)
        old = None
        if os.path.lexists(self.path) and (self.state is not None or any(self.path.iterdir())):
            old = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old-", dir=self.path.parent))
            os.rename(self.path, old)  # onto the new empty folder: atomic
        elif os.path.lexists(self.path):
            self.path.rmdir()  # empty, as checked
        try:
            os.rename(work, self.path)
        except OSError as err:  # appeared in the meantime: put back, keep the results
            if old is not None:
                os.rename(old, self.path)
            self._work.remove(work)
            raise WriteError(f"{self.path}: could not be put in place ({err.strerror}); it was "
                             f"left as it is, the new results are in {work}") from None
        self._work.remove(work)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.path

    @contextlib.contextmanager
    def aside(self, kind: str = "output") -> Iterator[Path]:
        """Write :attr:`path` itself, marked ``kind``: an older one aside, back if it raises."""
        old, existed = None, self.path.is_dir()
        if self.state is not None:
            old = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old-", dir=self.path.parent))
            os.rename(self.path, old)
        try:
            self.path.mkdir(exist_ok=True)
            mark_folder(self.path, kind)
            yield self.path
            seal_folder(self.path)
        except BaseException:
            shutil.rmtree(self.path, ignore_errors=True)
            if old is not None:
                os.rename(old, self.path)
            elif existed:
                self.path.mkdir(exist_ok=True)  # the empty folder it was
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def discard(self) -> None:
        """Remove the temporary folders not put in place."""
        for work in self._work:
            shutil.rmtree(work, ignore_errors=True)
        self._work.clear()

    def release(self) -> None:
        """Drop the lock (its file is removed)."""
        if self._lock is not None:
            with contextlib.suppress(OSError):
                self._lock_path.unlink()
            os.close(self._lock)
            self._lock = None


#: the first bytes of a lock file of eetrack's
LOCK_TEXT = b"eetrack lock\n"


def _lock(out: Path) -> tuple[int, Path]:
    """Take the lock ``.<name>.lock`` beside ``out``, or refuse: another run writes there.

    A file of that name that is not an eetrack lock (or a link) is neither used nor removed.
    """
    path = out.parent / f".{out.name}.lock"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        raise WriteError(f"{out}: cannot take the lock {path}: {err.strerror}") from None
    head = os.pread(fd, len(LOCK_TEXT), 0)
    if head not in (b"", LOCK_TEXT) or not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise WriteError(f"{out}: {path} exists and is not an eetrack lock; eetrack leaves it "
                         "alone: choose another --out")
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise WriteError(f"{out}: another eetrack run is writing it (lock {path}); wait for it "
                         "or choose another --out") from None
    os.pwrite(fd, LOCK_TEXT, 0)
    return fd, path


def claim_folder(out, overwrite: bool | None = False, inputs: Iterable[Path] = (),
                 option: str = "--out", kinds: tuple[str, ...] = ()) -> FolderClaim:
    """Check that ``out`` can receive a new output folder and lock it (module docstring).

    Parameters
    ----------
    out : str or Path
    overwrite : bool or None
        Allow replacing an earlier eetrack output (None: the command has no ``--overwrite``).
    inputs : iterable of Path
        Files and folders the run reads; ``out`` may neither be nor hold one.
    option : str
        The option that named ``out``, for the messages.
    kinds : tuple of str
        The kinds of eetrack folder (the marker's ``"eetrack"``) that may be replaced (): any.

    Raises
    ------
    WriteError
        If ``out`` is a file or a link, lies below a file, is a protected folder, holds files
        and is not eetrack's own output (or is, without ``overwrite``), its name is too long,
        its parent cannot be written, or another run holds its lock.
    """
    out = Path(out)
    for parent in [out, *out.parents]:
        if parent.is_symlink() and parent == out:
            raise WriteError(f"{option} {out}: is a symbolic link; eetrack does not replace "
                             "links (give the folder it points to, or another name)")
        if parent.exists() and not parent.is_dir():
            raise WriteError(f"{option} {out}: {parent} is a file, not a folder")
    reason = protected_reason(out, inputs)
    if reason is not None:
        raise WriteError(f"{option} {out}: {reason}; an output folder must be a new folder "
                         "of its own")
    check_name(out)
    used = out.is_dir() and any(out.iterdir())
    if used and not is_eetrack_output(out):
        raise WriteError(f"{option} {out}: exists and is not an empty folder, and its files are "
                         "not an eetrack output; eetrack does not replace it: choose another "
                         "(new or empty) folder")
    if used and not overwrite:
        offer = "pass --overwrite to replace it, or " if overwrite is not None else "remove it or "
        raise WriteError(f"{option} {out}: exists and is not an empty folder (an earlier "
                         f"eetrack output); {offer}choose another folder")
    if used and kinds and (marker := _json_dict(out / MARKER, ("eetrack", "id"))) and (
            kind := marker["eetrack"]) not in kinds:  # a sequence folder is no run's output
        raise WriteError(f"{option} {out}: is an eetrack {kind} folder, and this command "
                         f"replaces only its own ({kinds[0]}): choose another folder")
    if used:
        _check_only_own(out, option)
    existing = next(p for p in [out.parent, *out.parents] if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise WriteError(f"{option} {out}: {existing} is not writable")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, lock_path = _lock(out)
    return FolderClaim(out, _listing(out) if used else None, fd, lock_path)


def _check_only_own(out: Path, option: str) -> None:
    """Refuse to replace the output ``out`` if it holds anything eetrack did not write."""
    foreign = foreign_entries(out)
    if foreign is None:
        raise WriteError(f"{option} {out}: is an earlier eetrack output that does not list its "
                         "files, so eetrack cannot tell them from yours; it does not replace "
                         "it: remove it yourself or choose another folder")
    if foreign:
        more, them = (f" and {len(foreign) - 1} more", "them") if len(foreign) > 1 else ("", "it")
        raise WriteError(f"{option} {out}: holds {foreign[0]}{more}, which eetrack did not "
                         f"write; it does not replace the folder: move {them} out of it or "
                         "choose another folder")


@contextlib.contextmanager
def replacing_folder(out, overwrite: bool | None = False, inputs: Iterable[Path] = (),
                     kind: str = "", option: str = "--out", in_place: bool = False
                     ) -> Iterator[Path]:
    """Claim ``out``, yield a new marked folder to write, and put it in place when done.

    Only an earlier folder of ``kind`` is replaced. Nothing is left of the new folder when the
    block raises; ``out`` is then as it was. With
    ``in_place`` the folder yielded is ``out`` itself (for outputs that record their own paths,
    such as the demo's): an older output is moved aside first, and back when the block raises.
    """
    kinds = (kind, *LEGACY_KINDS.get(kind, ())) if kind else ()
    claim = claim_folder(out, overwrite, inputs, option, kinds=kinds)
    try:
        if in_place:
            with claim.aside(kind or "output") as work:
                yield work
        else:
            work = claim.new_folder(kind or "output")
            yield work
            claim.put_in_place(work)
    finally:
        claim.discard()
        claim.release()
