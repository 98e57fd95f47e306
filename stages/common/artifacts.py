"""Versioned artifacts: NPZ, MCAP and JSON files that say what they are and where they came from.

Every artifact carries a header::

    {"schema": {"name": ..., "version": ...},
     "provenance": {"stage", "package", "package_version", "config", "seed",
                    "inputs": [{"path", "sha256"[, "sha256_excludes"]}]},   # see input_record
     "meta": {...}}           # kind-specific, checked against the schema's `meta` JSON Schema

- NPZ: the header is the JSON string array ``__header__``; arrays as named in the schema.
- MCAP: the header is the metadata record ``regrind.header`` (key ``json``); each channel's
  messages are JSON objects ``{"t": s, "frame": i, <fields>}`` with a JSON Schema derived from the
  schema file. NaN travels as null.
- JSON: the header's keys sit at the top level beside ``data``.

Writes go to a temporary file (a folder: `atomic_dir`) in the target folder, flushed to the disk
and renamed into place, so a crash never leaves half an artifact; an existing output is kept
unless ``force``. The files of one command
(an artifact and its report or plot) are written inside `written_together` and put in place
together: a run interrupted at any point leaves all of them previous or all of them new (see
`written_together`). Files are byte-for-byte reproducible: no wall-clock times are written.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

import schemas

from .. import __version__
from .errors import InputError, OutputExistsError, SchemaError
from .schema import check_dims, check_fields, check_meta, check_version, message_json_schema, validate

HEADER_KEY = "__header__"
MCAP_HEADER_RECORD = "regrind.header"


# --------------------------------------------------------------------------------------------
# provenance


def sha256_of(path: str | Path) -> str:
    """sha256 of a file, or of a folder's files (sorted relative paths and contents)."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(str(p.relative_to(path)).encode())
            h.update(bytes.fromhex(sha256_of(p)))
        return h.hexdigest()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _measurement_members(path: Path) -> list[str]:
    """The zip members of an NPZ artifact whose schema marks them ``"measurement": true`` (values
    that differ between identical runs, e.g. a reference's per-frame ``solve_time``); [] for any
    other file."""
    if path.suffix.lower() != ".npz" or not path.is_file():
        return []
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            with zf.open(f"{HEADER_KEY}.npy") as f:
                kind = json.loads(str(np.load(f, allow_pickle=False).reshape(-1)[0]))["schema"]["name"]
        arrays = schemas.load(kind).get("arrays", {})
    except Exception:  # noqa: BLE001 - not a readable regrind NPZ: hashed as a plain file
        return []
    return sorted(f"{a}.npy" for a, spec in arrays.items() if spec.get("measurement") and f"{a}.npy" in names)


def input_record(path: str | Path) -> dict:
    """A provenance input: its path and sha256. An NPZ artifact with measurement arrays is hashed
    without them (``sha256_excludes`` names them): sha256 over its other members, sorted by name
    (name, then the sha256 of the stored .npy bytes), so the artifacts made from a reference do not
    change with its solve times."""
    path = Path(path)
    excluded = _measurement_members(path)
    if not excluded:
        return {"path": str(path), "sha256": sha256_of(path)}
    h = hashlib.sha256()
    with zipfile.ZipFile(path) as zf:
        for name in sorted(set(zf.namelist()) - set(excluded)):
            h.update(name.encode() + b"\0")
            h.update(hashlib.sha256(zf.read(name)).digest())
    return {"path": str(path), "sha256": h.hexdigest(), "sha256_excludes": [n.removesuffix(".npy") for n in excluded]}


def input_changed(inp: Mapping[str, Any], path: str | Path | None = None) -> bool:
    """Whether the file of a provenance input (at ``path``, default its recorded path) no longer
    has the recorded sha256 (computed the way `input_record` did)."""
    path = Path(path if path is not None else inp.get("path", ""))
    if "sha256_excludes" in inp:
        return input_record(path)["sha256"] != inp.get("sha256")
    return sha256_of(path) != inp.get("sha256")


def provenance(
    stage: str,
    config: Mapping[str, Any] | None = None,
    inputs: Sequence[str | Path] = (),
    seed: int | None = None,
) -> dict:
    return {
        "stage": stage,
        "package": "regrind",
        "package_version": __version__,
        "config": _jsonable(dict(config or {})),
        "seed": seed,
        "inputs": [input_record(p) for p in inputs],
    }


def make_header(kind: str, prov: dict, meta: Mapping[str, Any] | None = None) -> dict:
    schema = schemas.load(kind)
    return {"schema": {"name": kind, "version": schema["version"]}, "provenance": prov, "meta": _jsonable(dict(meta or {}))}


@dataclass
class Artifact:
    """A loaded artifact: its header and its data.

    ``data`` maps array name -> ndarray (NPZ), topic -> {field -> ndarray stacked over messages}
    (MCAP), or holds the JSON ``data`` object.
    """

    path: Path
    header: dict
    data: Any = field(repr=False)

    @property
    def kind(self) -> str:
        return self.header["schema"]["name"]

    @property
    def version(self) -> str:
        return self.header["schema"]["version"]

    @property
    def meta(self) -> dict:
        return self.header.get("meta", {})

    @property
    def provenance(self) -> dict:
        return self.header.get("provenance", {})


# --------------------------------------------------------------------------------------------
# atomic writing


@contextlib.contextmanager
def atomic_path(path: str | Path, force: bool = False, kind: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place if the block succeeds
    (``kind``: the artifact kind written, see `check_output`). Inside a `written_together` block
    the finished temporary file waits for the block's end and is put in place with the others."""
    path = Path(path)
    check_output(path, force, kind=kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the name is known before the file exists, so a Ctrl-C at any point after it is created finds
    # it in the `finally` (tempfile.mkstemp creates the file before its caller learns the name)
    tmp_path: Path | None = None
    try:
        while True:  # a new empty file .<name>.<pid>.<random>.tmp, created exclusively
            tmp_path = path.parent / f"{temp_prefix(path)}{os.urandom(6).hex()}.tmp"
            try:
                os.close(os.open(tmp_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
                break
            except FileExistsError:  # (another's file: never ours to remove)
                tmp_path = None
        group = _GROUPS[-1] if _GROUPS else None
        yield tmp_path
        if tmp_path.exists():
            _umask_mode(tmp_path)
            _fsync(tmp_path)  # its bytes on the disk before the rename makes it the output
        if group is None:
            os.replace(tmp_path, path)
            _fsync(path.parent)
        else:
            group.append((tmp_path, path))
            tmp_path = None
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | Path, force: bool = False, kind: str | None = None) -> Iterator[Path]:
    """Yield a new empty temporary folder beside ``path`` (``.<name>.<pid>.<random>.tmp``); if the
    block succeeds it takes the place of ``path`` (``kind``: the artifact kind of a folder's
    manifest, see `check_output`): its files are flushed to the disk, a previous folder is moved
    aside (``.<name>.old.<pid>``), the new one renamed in and the previous one removed; interrupted
    between the two renames, the previous folder goes back. On any exception, a Ctrl-C included,
    the temporary folder is removed (the previous output stays); what a kill leaves is removed, or
    put back, by the next check of ``path`` (`remove_stale_temps`). Its rename is its own: a folder
    is not one of the files of a `written_together` block."""
    import shutil

    path = Path(path)
    check_output(path, force, folder=True, kind=kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp: Path | None = None
    try:
        while True:  # named before it is made, as in `atomic_path`
            tmp = path.parent / f"{temp_prefix(path)}{os.urandom(6).hex()}.tmp"
            try:
                os.mkdir(tmp, 0o700)
                break
            except FileExistsError:  # (another's folder: never ours to remove)
                tmp = None
        yield tmp
        _umask_mode(tmp, folder=True)
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                _fsync(f)
        if path.exists():
            old = path.with_name(f".{path.name}.old.{os.getpid()}")
            os.rename(path, old)
            try:
                os.rename(tmp, path)
                tmp = None
                shutil.rmtree(old, ignore_errors=True)
            except BaseException:  # interrupted: the previous folder goes back, or (the new one in) goes
                if path.exists():
                    _rmtree(old)
                else:
                    os.rename(old, path)
                raise
        else:
            os.rename(tmp, path)
            tmp = None
        _fsync(path.parent)
    finally:
        if tmp is not None and tmp.exists():
            _rmtree(tmp)


def _rmtree(folder: Path) -> None:
    """Remove a folder and its files; a Ctrl-C while they are removed first finishes the removal."""
    import shutil

    try:
        shutil.rmtree(folder, ignore_errors=True)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _fsync(path: Path) -> None:
    """Flush a file's bytes, or a folder's entries (the renames done in it), to the disk, so a power
    cut after a rename finds the new file whole; nothing where the system cannot (a folder on
    some platforms)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# the finished temporary files of the open `written_together` blocks (innermost last): (tmp, final)
_GROUPS: list[list[tuple[Path, Path]]] = []


@contextlib.contextmanager
def written_together(remove: Sequence[str | Path] = ()) -> Iterator[None]:
    """The outputs written inside this block (`atomic_path`: artifacts, plots, scenes) are put in
    place together at its end, or none is. An error or a Ctrl-C inside the block removes their
    temporary files (the previous outputs stay). At the end a journal
    ``.<first output>.<pid>.commit`` listing the renames is put beside the first output (one
    beside the outputs of each other folder, written before it) and the renames are done, the first
    output (the artifact a Makefile waits for) last; a Ctrl-C during them finishes them first.
    Once that journal exists the new set is decided: a kill (SIGKILL) during the renames leaves it,
    and the next command that writes or reads a file in that folder completes the renames
    (`finish_interrupted_writes`); a kill before it leaves only temporary files, which are removed.
    ``remove``: files the new set replaces that are no output (a stage's own working file beside
    them, train's ``metrics.jsonl.partial``), removed with the renames (listed in the journal, so
    whatever finishes the renames removes them too) and kept when the set is not put in place."""
    group: list[tuple[Path, Path]] = []
    _GROUPS.append(group)
    journal = None
    try:
        try:
            yield
        finally:
            _GROUPS.remove(group)
        if len(group) == 1 and not remove:
            os.replace(*group[0])
            _fsync(group[0][1].parent)
        elif group:
            journal = _journal(group, remove)
            _write_journals(journal)
            _roll_forward(journal)
    except BaseException:
        if journal is not None and Path(journal["commit"]).exists():
            _roll_forward(journal)  # decided: finish what a Ctrl-C stopped, then let it end the run
        raise
    finally:
        if journal is None or not Path(journal["commit"]).exists():  # (no-op once rolled forward)
            for tmp, _ in group:
                tmp.unlink(missing_ok=True)
            for j in journal["journals"] if journal else ():
                Path(j).unlink(missing_ok=True)
                Path(j + ".tmp").unlink(missing_ok=True)


_JOURNAL_SUFFIX = ".commit"


def _journal(group: list[tuple[Path, Path]], remove: Sequence[str | Path] = ()) -> dict:
    """The journal of a `written_together` group: the renames, the first output (the artifact) last
    (while it is still the previous one, make, which waits for it, runs the stage again), the
    files to remove after them, and the journal files: one beside the outputs of each folder but
    the first output's, then the first output's (the commit journal)."""
    pid = os.getpid()
    first: dict[Path, str] = {}
    for _, final in group:
        first.setdefault(final.parent.absolute(), final.name)
    journals = [str(folder / f".{name}.{pid}{_JOURNAL_SUFFIX}") for folder, name in first.items()]
    renames = [[str(tmp.absolute()), str(final.absolute())] for tmp, final in reversed(group)]
    return {"commit": journals[0], "journals": journals[1:] + journals[:1], "renames": renames,
            "remove": [str(Path(p).absolute()) for p in remove]}


def _write_journals(journal: Mapping[str, Any]) -> None:
    """Put the journal files in place in order (each complete before its rename): the commit
    journal, last, decides the new set."""
    for j in journal["journals"]:
        Path(j + ".tmp").write_text(json.dumps(journal, indent=1) + "\n")
        _fsync(Path(j + ".tmp"))
        os.replace(j + ".tmp", j)
        _fsync(Path(j).parent)


def _roll_forward(doc: Mapping[str, Any]) -> None:
    """Do the renames of a committed journal that are not done yet and remove the files it lists
    for removal, then remove its journals (the commit journal last)."""
    for tmp, final in doc["renames"]:
        with contextlib.suppress(FileNotFoundError):  # (done already)
            os.replace(tmp, final)
    for p in doc.get("remove", ()):
        Path(p).unlink(missing_ok=True)
    for folder in sorted({str(Path(final).parent) for _, final in doc["renames"]}):
        _fsync(Path(folder))
    for j in doc["journals"]:
        Path(j).unlink(missing_ok=True)


def finish_interrupted_writes(folder: str | Path) -> None:
    """Complete what a killed `written_together` left in ``folder``: a journal of a process that
    no longer runs has its renames done when its commit journal exists (the new set was complete),
    else (killed while writing the journals) its temporary files and it are removed."""

    folder = Path(folder)
    if not folder.is_dir():
        return
    pat = re.compile(rf"\..+\.(\d+){re.escape(_JOURNAL_SUFFIX)}(\.tmp)?")
    for p in sorted(folder.iterdir()):
        mt = pat.fullmatch(p.name)
        if mt is None or _alive(int(mt.group(1)), _changed_at(p)):
            continue
        if mt.group(2):  # a journal not yet in place: nothing was renamed
            p.unlink(missing_ok=True)
            continue
        try:
            doc = json.loads(p.read_text())
        except FileNotFoundError:  # finished by a reader beside us
            continue
        if Path(doc["commit"]).exists():
            _roll_forward(doc)
        else:
            for tmp, _ in doc["renames"]:
                Path(tmp).unlink(missing_ok=True)
            p.unlink(missing_ok=True)


def temp_prefix(path: str | Path) -> str:
    """The name prefix of a temporary file or folder written beside ``path`` by this process:
    ``.<name>.<pid>.`` (see `remove_stale_temps`)."""
    return f".{Path(path).name}.{os.getpid()}."


def _alive(pid: int, since: float | None = None) -> bool:
    """Whether the process ``pid`` that named a temporary file may still be writing it. Not where
    no process has that pid, nor where it is a zombie (killed, not yet reaped), nor where it
    started after ``since`` (the file's st_ctime, which its writer's create or rename set): pids
    are reused (32768 of them on many Linux machines), and a killed writer's pid soon names
    another process, which would keep its files forever."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        pass
    started = _process_start(pid)
    if started is None:  # (no /proc to ask: trust the pid)
        return True
    if started == "zombie":
        return False
    return since is None or started <= since


def _changed_at(p: Path) -> float | None:
    try:
        return p.lstat().st_ctime
    except OSError:
        return None


def _process_start(pid: int) -> float | str | None:
    """When process ``pid`` started (epoch seconds, rounded down: the boot time counts in whole
    seconds, so never later than the truth), "zombie" for one that has exited, None where /proc
    cannot say."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        boot = next(float(ln.split()[1]) for ln in Path("/proc/stat").read_text().splitlines()
                    if ln.startswith("btime "))
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3, starttime 22
        if fields[0] == "Z":
            return "zombie"
        return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def remove_stale_temps(path: str | Path) -> None:
    """Remove what a killed run (SIGKILL, a crash) left beside ``path``: temporary files or folders
    ``.<name>.<pid>.<random>.tmp`` whose process no longer runs, and a capture folder's previous
    version ``.<name>.old.<pid>`` (put back at ``path`` if the kill came between synth's two
    renames, else removed). A Ctrl-C cleans up itself; a kill cannot, so the next write does.
    First, what a killed `written_together` left in that folder is completed or removed
    (`finish_interrupted_writes`)."""
    import shutil

    path = Path(path)
    if not path.parent.is_dir():
        return
    finish_interrupted_writes(path.parent)
    pat = re.compile(rf"\.{re.escape(path.name)}\.(?:old\.(\d+)|(\d+)\.[a-z0-9_]+\.tmp)")
    for p in path.parent.iterdir():
        mt = pat.fullmatch(p.name)
        if mt is None or _alive(int(mt.group(1) or mt.group(2)), _changed_at(p)):
            continue
        if mt.group(1) and p.is_dir() and not path.exists():
            os.rename(p, path)
        elif p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def check_output(path: str | Path, force: bool, suffix: str | Sequence[str] | None = None,
                 folder: bool = False, inputs: Sequence[str | Path] = (), kind: str | None = None) -> None:
    """Fail early (before any work) when an output exists and --force is not given, when it
    exists as the wrong thing (a folder for a file output; a file for a ``folder`` output, which
    --force must not replace either), when it is one of ``inputs`` (never overwritten, even with
    --force), (given ``suffix``, e.g. ".npz") when its name does not end so, when its folder
    cannot be written, or when --force would replace a file of another kind than the stage
    writes (``kind``: an artifact kind; PNG, MJCF and video files are judged by their suffix).
    First, what a killed earlier run left beside it is cleaned up (`remove_stale_temps`)."""
    path = Path(path)
    remove_stale_temps(path)
    if suffix is not None:
        allowed = (suffix,) if isinstance(suffix, str) else tuple(suffix)
        if path.suffix.lower() not in allowed:
            raise InputError(path, None, f"output must end in {' or '.join(allowed)}")
    for src in inputs:
        if path.exists() and Path(src).exists() and os.path.samefile(path, src):
            raise InputError(path, None, "is also an input of this command; write the output to another file")
    if folder and path.exists() and not path.is_dir():
        raise InputError(path, None, "is a file; expected a folder path for the output")
    if not folder and path.is_dir():
        raise InputError(path, None, "is a folder; expected a file path for the output")
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force to overwrite")
    check_writable(path, folder)
    if path.exists():
        _check_replaceable(path, kind)


def _check_replaceable(path: Path, kind: str | None) -> None:
    """--force replaces only what the stage writes: a file of ``kind`` (or, without one, of the
    kind its suffix names), an empty file, or a folder that is empty or holds a ``kind`` capture."""
    if path.is_dir():
        if kind is None or not any(path.iterdir()):
            return
        found = _file_kind(path / "capture.json") if (path / "capture.json").is_file() else None
    elif path.stat().st_size == 0:
        return
    else:
        found = _file_kind(path)
    want = kind or _SUFFIX_KIND.get(path.suffix.lower())
    if want is None or found == want or (want == "artifact" and found is not None and found not in _FILE_KINDS):
        return
    what = _describe(found) if found else "not a file this stage writes"
    if path.is_dir():
        what = f"a folder holding {what}" if found else "a folder of other files"
    raise InputError(path, None, f"exists and is {what}; --force replaces only {_describe(want)} "
                     "(move it away or choose another output path)")


def _describe(want: str) -> str:
    return {"artifact": "a regrind artifact", "png": "a PNG image", "mjcf": "an MJCF scene file",
            "mp4": "an MP4 video", "gif": "a GIF"}.get(want, f"{'an' if want[:1] in 'aeiou' else 'a'} '{want}' artifact")


# the kind an existing output must be for --force to replace it, by suffix (regrind artifacts by
# their header's schema name: any artifact for these suffixes unless the stage names the kind)
_SUFFIX_KIND = {".png": "png", ".xml": "mjcf", ".mp4": "mp4", ".gif": "gif", ".npz": "artifact",
                ".mcap": "artifact", ".json": "artifact"}
_FILE_KINDS = ("png", "mjcf", "mp4", "gif")


_MJCF_ROOT = re.compile(rb"(?:\xef\xbb\xbf)?\s*(?:<\?xml.*?\?>\s*)?(?:<!--.*?-->\s*)*<mujoco[\s>/]", re.S)


def _file_kind(path: Path) -> str | None:
    """What an existing file is: a regrind artifact's schema name, 'png', 'mjcf', 'mp4', 'gif', or None."""
    with open(path, "rb") as f:
        head = f.read(4096)
        # XML: MJCF when its root element is <mujoco>, after any declaration and comments (a
        # scene's provenance comment lists every mesh file it was built from: WUJI's fills 5 KB)
        if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"<") and _MJCF_ROOT.match(head + f.read((1 << 20) - len(head))):
            return "mjcf"
    if head.startswith(b"\x89PNG"):
        return "png"
    if head.startswith(b"GIF8"):
        return "gif"
    if head[4:8] == b"ftyp":
        return "mp4"
    container = _container_of(path)
    return _kind_of(path, container) if container else None


def check_writable(path: str | Path, folder: bool = False) -> None:
    """Fail (before any work) when the output ``path`` cannot be created: its nearest existing
    folder is a file or cannot be written (checked by creating and removing a probe file
    ``.regrind-probe.<pid>.<thread>.tmp`` there: its own name in each process and thread, removed
    whatever happens, even a Ctrl-C; one a kill left is removed by the next check there)."""
    import threading

    path = Path(path).absolute()
    probes = [path] if folder and path.is_dir() else []
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(parent, None, f"is a file, not a folder: cannot write {path}")
    for d in [parent] + probes:
        _remove_stale_probes(d)
        probe = d / f"{PROBE_PREFIX}{os.getpid()}.{threading.get_ident()}.tmp"
        try:
            try:
                os.close(os.open(probe, os.O_WRONLY | os.O_CREAT, 0o600))
            except OSError as e:
                raise InputError(d, None, f"cannot be written ({e.strerror}): cannot write the output {path}") from None
            with contextlib.suppress(OSError):
                os.unlink(probe)
        except BaseException:  # a Ctrl-C at any point after the probe's name was made: it goes too
            with contextlib.suppress(OSError):
                os.unlink(probe)
            raise


PROBE_PREFIX = ".regrind-probe."


def _remove_stale_probes(folder: Path) -> None:
    """Remove the writability probes that killed processes left in ``folder``."""

    pat = re.compile(rf"{re.escape(PROBE_PREFIX)}(\d+)\.\d+\.tmp")
    with contextlib.suppress(OSError):  # (an unreadable folder is reported by the probe)
        for p in folder.iterdir():
            mt = pat.fullmatch(p.name)
            if mt is not None and not _alive(int(mt.group(1)), _changed_at(p)):
                p.unlink(missing_ok=True)


def _umask_mode(path: Path, folder: bool = False) -> None:
    """Give a temporary file or folder (created 0600 or 0700) the mode a new one gets here (0666 or
    0777 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, (0o777 if folder else 0o666) & ~mask)


# --------------------------------------------------------------------------------------------
# NPZ


def write_npz(path: str | Path, kind: str, arrays: Mapping[str, Any], prov: dict,
              meta: Mapping[str, Any] | None = None, force: bool = False) -> Path:
    """Validate ``arrays`` against schema ``kind`` and write them with a header, atomically."""
    header = make_header(kind, prov, meta)
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    _validate_npz(str(path), schemas.load(kind), header, arrays)
    with atomic_path(path, force, kind) as tmp:
        # zipfile with fixed timestamps, so the same arrays give the same bytes (np.savez stamps now)
        zf = zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED)
        try:
            for name, arr in [(HEADER_KEY, np.array(json.dumps(header, sort_keys=True)))] + sorted(arrays.items()):
                buf = io.BytesIO()
                # (np.ascontiguousarray would turn 0-d arrays such as the header into shape (1,))
                arr = arr if arr.flags.c_contiguous else np.ascontiguousarray(arr)
                np.lib.format.write_array(buf, arr, allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, buf.getvalue())
        except BaseException:
            # a Ctrl-C inside writestr can leave its member open, and closing then raises a
            # ValueError in place of the KeyboardInterrupt (the temporary file goes either way)
            with contextlib.suppress(ValueError):
                zf.close()
            raise
        zf.close()
    return Path(path)


def read_npz(path: str | Path, kind: str | None = None) -> Artifact:
    path = Path(path)
    _exists(path, "NPZ", kind)
    if not zipfile.is_zipfile(path):  # np.load would try it as a pickle and suggest allow_pickle
        raise InputError(path, None, "is not an NPZ file (not a zip archive: truncated, or another kind of file)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # zip or npy damage
        raise InputError(path, None, f"is not a readable NPZ file ({type(e).__name__}: {e})") from None
    if HEADER_KEY not in arrays:
        raise SchemaError(path, HEADER_KEY, "is missing: not a regrind artifact")
    header = parse_npz_header(path, arrays.pop(HEADER_KEY))
    schema = _schema_for(path, header, kind)
    _validate_npz(str(path), schema, header, arrays)
    return Artifact(path, header, arrays)


def parse_npz_header(path: str | Path, arr: np.ndarray) -> dict:
    """The JSON header of an NPZ artifact (a 0-d string array; files written before this was fixed hold it as shape (1,))."""
    arr = np.asarray(arr)
    try:
        if arr.dtype.kind != "U" or arr.size != 1:
            raise ValueError(f"a {arr.dtype} array of shape {arr.shape}")
        header = json.loads(str(arr.reshape(-1)[0]))
    except (ValueError, json.JSONDecodeError) as e:
        raise SchemaError(path, HEADER_KEY, f"is not a JSON header string ({e})") from None
    if not isinstance(header, dict):
        raise SchemaError(path, HEADER_KEY, "is not a JSON object")
    return header


def _validate_npz(source: str, schema: dict, header: dict, arrays: Mapping[str, np.ndarray]) -> None:
    check_version(source, schema, header["schema"]["name"], header["schema"]["version"])
    dims = check_fields(source, schema.get("arrays", {}), arrays)
    check_meta(source, schema, header.get("meta", {}))
    check_dims(source, schema, dims, header.get("meta", {}))


# --------------------------------------------------------------------------------------------
# MCAP


def write_mcap(path: str | Path, kind: str, channels: Mapping[str, Mapping[str, Any]], prov: dict,
               meta: Mapping[str, Any] | None = None, force: bool = False) -> Path:
    """Write an MCAP artifact. ``channels`` maps topic -> {field -> array stacked over messages};
    every channel needs ``t`` (s, strictly increasing) and gets ``frame`` if absent."""
    from mcap.writer import Writer

    schema = schemas.load(kind)
    header = make_header(kind, prov, meta)
    stacked = {topic: {k: np.asarray(v) for k, v in fields.items()} for topic, fields in channels.items()}
    for fields in stacked.values():
        fields.setdefault("frame", np.arange(len(fields["t"]), dtype=np.int64))
    _validate_mcap(str(path), schema, header, stacked)
    with atomic_path(path, force, kind) as tmp:
        with open(tmp, "wb") as f:
            w = Writer(f)
            w.start(profile="", library=f"regrind {__version__}")
            w.add_metadata(MCAP_HEADER_RECORD, {"json": json.dumps(header, sort_keys=True)})
            for topic in sorted(stacked):
                spec = schema["channels"][topic]
                sid = w.register_schema(
                    name=f"regrind.{kind}{topic.replace('/', '.')}",
                    encoding="jsonschema",
                    data=json.dumps(message_json_schema(spec)).encode(),
                )
                cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
                fields = stacked[topic]
                names = [n for n in spec["fields"] if n in fields]
                columns = {n: _to_json_lists(fields[n]) for n in names}
                for i, t in enumerate(fields["t"]):
                    msg = {n: columns[n][i] for n in names}
                    stamp = int(round(float(t) * 1e9))
                    w.add_message(cid, log_time=max(stamp, 0), data=json.dumps(msg).encode(),
                                  publish_time=max(stamp, 0), sequence=i)
            w.finish()
    return Path(path)


def read_mcap(path: str | Path, kind: str | None = None) -> Artifact:
    from mcap.reader import make_reader

    path = Path(path)
    _exists(path, "MCAP", kind)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            header = None
            for rec in reader.iter_metadata():
                if rec.name == MCAP_HEADER_RECORD:
                    header = json.loads(rec.metadata["json"])
            if header is None:
                raise SchemaError(path, MCAP_HEADER_RECORD, "metadata record is missing: not a regrind artifact")
            schema = _schema_for(path, header, kind)
            rows: dict[str, list[dict]] = {}
            for _, channel, message in reader.iter_messages(log_time_order=False):
                rows.setdefault(channel.topic, []).append(json.loads(message.data))
    except (SchemaError, InputError):
        raise
    except Exception as e:
        raise InputError(path, None, f"is not a complete MCAP file (truncated or damaged: {type(e).__name__}: {e})") from None
    data = {}
    for topic, msgs in rows.items():
        spec = schema.get("channels", {}).get(topic)
        if spec is None:
            continue  # channels added by a newer minor version are ignored
        data[topic] = {n: _column(path, f"{topic}.{n}", [m.get(n) for m in msgs], s)
                       for n, s in spec["fields"].items() if msgs and n in msgs[0]}
    _validate_mcap(str(path), schema, header, data)
    return Artifact(path, header, data)


def _validate_mcap(source: str, schema: dict, header: dict, data: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    check_version(source, schema, header["schema"]["name"], header["schema"]["version"])
    for topic, spec in schema.get("channels", {}).items():
        if topic not in data:
            if spec.get("required", True):
                raise SchemaError(source, topic, "channel is missing")
            continue
        # stacked arrays carry a leading message axis, shared by every field of the channel
        per_message = {n: dict(f, shape=["messages"] + list(f.get("shape", []))) for n, f in spec["fields"].items()}
        check_fields(source, per_message, data[topic], prefix=f"{topic}.")
    for topic in data:
        if topic not in schema.get("channels", {}):
            raise SchemaError(source, topic, f"is not a channel of schema {schema['name']}")
    check_meta(source, schema, header.get("meta", {}))


def _to_json_lists(arr: np.ndarray) -> list:
    if arr.dtype.kind == "f":
        obj = arr.astype(object)
        obj[~np.isfinite(arr)] = None
        return obj.tolist()
    return arr.tolist()


def _column(path: Path, label: str, values: list, spec: dict) -> np.ndarray:
    """`_from_json_column`, with a message whose value is missing, of another shape or not a
    number named in one line (numpy's own error names neither the field nor the message)."""
    try:
        return _from_json_column(values, spec)
    except (ValueError, TypeError):
        pass
    first = np.shape(values[0]) if values[0] is not None else None
    for i, v in enumerate(values):
        try:
            _from_json_column([v], spec)  # raises for a value that is not of the field's dtype
            ok = v is not None and np.shape(v) == first
        except (ValueError, TypeError):
            ok = False
        if not ok:
            raise SchemaError(path, label, f"in message {i}: {v!r:.60} is missing or not a {spec.get('dtype', 'float')} "
                              f"value of the shape of message 0's ({first})")
    raise SchemaError(path, label, f"is not a {spec.get('dtype', 'float')} array")


def _from_json_column(values: list, spec: dict) -> np.ndarray:
    kind = spec.get("dtype", "float")
    if kind == "float":
        return np.array(values, dtype=object).astype(np.float64) if values else np.zeros((0,))
    if kind == "int":
        return np.asarray(values, dtype=np.int64)
    if kind == "bool":
        return np.asarray(values, dtype=bool)
    return np.asarray(values, dtype=str)


# --------------------------------------------------------------------------------------------
# JSON


def write_json(path: str | Path, kind: str, data: Any, prov: dict, meta: Mapping[str, Any] | None = None,
               force: bool = False) -> Path:
    header = make_header(kind, prov, meta)
    schema = schemas.load(kind)
    doc = dict(header, data=_jsonable(data))
    _validate_json(str(path), schema, doc)
    with atomic_path(path, force, kind) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return Path(path)


def read_json(path: str | Path, kind: str | None = None) -> Artifact:
    path = Path(path)
    _exists(path, "JSON", kind)
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, None, f"is not valid JSON ({e})") from None
    if not isinstance(doc, dict) or "schema" not in doc:
        raise SchemaError(path, "schema", "is missing: not a regrind artifact")
    schema = _schema_for(path, doc, kind)
    _validate_json(str(path), schema, doc)
    return Artifact(path, {k: v for k, v in doc.items() if k != "data"}, doc.get("data"))


def _validate_json(source: str, schema: dict, doc: dict) -> None:
    check_version(source, schema, doc["schema"]["name"], doc["schema"]["version"])
    check_meta(source, schema, doc.get("meta", {}))
    if "data" in schema:
        import jsonschema

        try:
            validate(doc.get("data"), schema["data"])
        except jsonschema.ValidationError as e:
            p = ".".join(str(x) for x in e.absolute_path) or "(root)"
            raise SchemaError(source, f"data.{p}", e.message) from None


# --------------------------------------------------------------------------------------------
# any artifact


def read_artifact(path: str | Path, kind: str | None = None) -> Artifact:
    """Read any regrind artifact by its extension, checking it against its schema
    (and, when ``kind`` is given, that it is of that kind)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return read_npz(path, kind)
    if suffix == ".mcap":
        return read_mcap(path, kind)
    if suffix == ".json":
        return read_json(path, kind)
    if path.is_dir() and (path / "capture.json").exists():
        return read_json(path / "capture.json", kind)
    raise InputError(path, None, "unknown artifact type; expected .npz, .mcap, .json or a capture folder")


def _exists(path: Path, container: str | None = None, kind: str | None = None) -> None:
    """The input is an existing file of ``container`` ("NPZ", "MCAP", "JSON"), judged by its first
    bytes; first, the files a killed `written_together` left half in place beside it are completed."""
    try:
        finish_interrupted_writes(path.parent)
    except OSError as e:
        raise InputError(path, None, f"is one of the outputs of a killed command whose renames cannot be "
                         f"finished ({e.strerror}: {e.filename}); run that command again") from None
    if not path.exists():
        raise InputError(path, None, "does not exist")
    want = f"a '{kind}' artifact" if kind else "a regrind artifact"
    if path.is_dir():
        raise InputError(path, None, f"is a folder; expected a file ({want}" + (f", {container})" if container else ")"))
    if container is None:
        return
    found = _container_of(path)
    if found is not None and found != container:
        what = _kind_of(path, found)
        what = f"a '{what}' artifact ({found})" if what else f"an {found} file"
        raise SchemaError(path, None, f"is {what}; expected {want} ({container})")


_MAGIC = {b"PK\x03\x04": "NPZ", b"\x89MCAP": "MCAP"}


def _container_of(path: Path) -> str | None:
    with open(path, "rb") as f:
        head = f.read(8)
    for magic, name in _MAGIC.items():
        if head.startswith(magic):
            return name
    return "JSON" if head.lstrip()[:1] in (b"{", b"[") else None


def _kind_of(path: Path, container: str) -> str | None:
    """The schema name in a file's header, or None when it has none or cannot be read."""
    try:
        if container == "NPZ":
            with np.load(path, allow_pickle=False) as z:
                return parse_npz_header(path, z[HEADER_KEY])["schema"]["name"]
        if container == "JSON":
            return json.loads(path.read_text())["schema"]["name"]
        if container == "MCAP":
            from mcap.reader import make_reader

            with open(path, "rb") as f:
                for rec in make_reader(f).iter_metadata():
                    if rec.name == MCAP_HEADER_RECORD:
                        return json.loads(rec.metadata["json"])["schema"]["name"]
    except Exception:  # noqa: BLE001 - only used to word an error message
        return None
    return None


def _schema_for(path: Path, header: dict, kind: str | None) -> dict:
    try:
        name = header["schema"]["name"]
        version = header["schema"]["version"]
    except (KeyError, TypeError):
        raise SchemaError(path, "schema", "header has no schema name/version") from None
    if kind is not None and name != kind:
        raise SchemaError(path, "schema.name", f"is '{name}', expected a '{kind}' artifact")
    try:
        schema = schemas.load(name)
    except KeyError:
        raise SchemaError(path, "schema.name", f"'{name}' is not a known artifact kind; known: {', '.join(schemas.available())}") from None
    check_version(str(path), schema, name, version)
    return schema


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
