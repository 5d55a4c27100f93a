"""A run's folder is one unit: locked while written, marked unfinished until complete, proven on reading.

Life of a folder written by ``cosim run`` (and by :func:`cosim.run` with ``out=``,
:meth:`cosim.Result.write`, every sweep case)::

    begin    lock OUT/.cosim-lock (a second run into OUT fails at once, exit 2); remove what an
             earlier run wrote there (the files its manifest lists, our result and plot names,
             our temporary files; nothing else); write manifest.json with status "running"
    write    results.* and summary.json (each all or nothing), then manifest.json, last and
             atomically: run id, status, rows, start and end, the run's identity (effective
             scenario document after overrides and its hash, FMU file hashes, cosim version)
             and every file's size and SHA-256. Signals are held while writing (the write
             completes, then the command exits 130/143)
    plots    PNGs drawn later are added to the manifest's ``plots``

A folder killed before ``write`` finishes keeps ``status: running``: :func:`verify` refuses it as
unfinished. :func:`verify` (used by :func:`cosim.read_results`, ``cosim plot`` and ``--reference``)
checks the manifest against the folder: status, every file's size and hash (a truncated or edited
file), the summary's run id, the row count, and that no result file of another run lies beside
(a ``results.parquet`` left by an earlier run). Any mismatch is a :class:`ResultsError` naming
the folder and the file.

Policy for an existing folder: a new run **replaces** what an earlier run wrote there and says
so on stderr (the earlier run id and scenario); files that cosim did not write are left alone.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import uuid
from pathlib import Path

from ..errors import CosimError, OutputError

MANIFEST = "manifest.json"
LOCK = ".cosim-lock"
SCHEMA = 1
#: result files, in the order a reader prefers them
RESULT_FILES = ("results.parquet", "results.mat", "results.csv")
SUMMARY = "summary.json"
#: files of ours an earlier run may have left (plots: cosim.plots_run)
PLOT_FILES = ("time_responses.png", "time_window.png", "force_tracking.png", "events.png", "comfort_psd.png",
              "force_velocity.png", "work_loop.png")


class ResultsError(CosimError, ValueError):
    """A results folder or file that cannot be read, or that is not the complete run it claims to be."""

    exit_code = 2


class FolderBusy(OutputError):
    """Another process is writing a run into this folder now."""


def shown(path, limit: int = 160) -> str:
    """``path`` for a message: at most ``limit`` characters (an over-long path keeps its start and end)."""
    text = str(path)
    return text if len(text) <= limit else f"{text[: limit // 2 - 2]}...{text[-(limit // 2 - 1):]}"


def refuse_non_folder(out: Path, label: str) -> None:
    """:class:`OutputError` (exit 2) when ``out`` exists and is not a folder or cannot even be looked at (a name
    too long, a loop of links); a missing path, or one through a file, is left to ``mkdir`` to report."""
    import stat

    try:
        is_dir = stat.S_ISDIR(out.stat().st_mode)
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise OutputError(f"{label}: cannot write there: {exc.strerror or exc}", exit_code=2) from None
    if not is_dir:
        raise OutputError(f"{label}: exists and is not a folder", exit_code=2)


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def new_run_id() -> str:
    return uuid.uuid4().hex


def strict_json(obj, **kw) -> str:
    """JSON that every parser accepts: a non-finite float becomes ``null`` (JSON has no NaN)."""

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        try:
            import numpy as np

            if isinstance(x, np.generic):
                return clean(x.item())
            if isinstance(x, np.ndarray):
                return clean(x.tolist())
        except ImportError:  # pragma: no cover
            pass
        return x

    return json.dumps(clean(obj), allow_nan=False, default=str, **kw)


def file_digest(path: Path) -> dict:
    import hashlib

    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
            n += len(block)
    return {"bytes": n, "sha256": h.hexdigest()}


def read_manifest(folder: Path) -> dict | None:
    """The folder's manifest, or None when there is none; a malformed one is a :class:`ResultsError`."""
    p = Path(folder) / MANIFEST
    try:
        text = p.read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{p}: cannot read the manifest ({exc})") from None
    try:
        m = json.loads(text)
    except ValueError as exc:
        raise ResultsError(f"{p}: malformed manifest ({exc})") from None
    if not isinstance(m, dict) or not isinstance(m.get("run_id"), str) or not isinstance(m.get("files", {}), dict):
        raise ResultsError(f"{p}: malformed manifest (no run_id or files)")
    return m


class RunFolder:
    """One run's output folder (see the module docstring). Use :meth:`begin`, :meth:`write`, :meth:`release`."""

    def __init__(self, path: Path, run_id: str, fd: int | None, replaced: dict | None):
        self.path, self.run_id, self._fd, self.replaced = Path(path), run_id, fd, replaced
        self.started = now()
        self.manifest: dict | None = None

    # ------------------------------------------------------------------ begin
    @classmethod
    def begin(cls, path, option: str = "--out", run_id: str | None = None, identity: dict | None = None,
              scenario: str | None = None) -> "RunFolder":
        """Create/lock ``path``, clear an earlier run's files and mark the folder as being written.

        Raises :class:`OutputError` (exit 2) when ``path`` is a file, cannot be written, or another
        process holds the folder's lock.
        """
        import fcntl


        out = Path(path)
        label = f"{option} {shown(out)}" if option else shown(out)
        refuse_non_folder(out, label)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            why = exc.strerror or exc
            raise OutputError(f"{label}: cannot write there: {why}" if option else
                              f"{label}: cannot create the results folder ({why})", exit_code=2) from None
        try:
            fd = os.open(out / LOCK, os.O_CREAT | os.O_RDWR, 0o644)
        except OSError as exc:
            raise OutputError(f"{label}: cannot write there: {exc.strerror or exc}", exit_code=2) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            try:
                holder = os.read(fd, 64).decode(errors="replace").strip()
            except OSError:
                pass
            os.close(fd)
            raise FolderBusy(f"{label}: another cosim run is writing into this folder now"
                             f"{f' (pid {holder})' if holder else ''}; wait for it or choose another --out",
                             exit_code=2) from None
        from . import interrupt

        try:
            with interrupt.deferred():  # a signal now waits: the folder is either as it was or marked running
                os.ftruncate(fd, 0)
                os.pwrite(fd, str(os.getpid()).encode(), 0)
                replaced = cls._clear(out)
                self = cls(out, run_id or new_run_id(), fd, replaced)
                self._write_manifest({"status": "running", "pid": os.getpid(), "identity": _short(identity),
                                      "scenario": scenario})
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"{label}: cannot write there: {exc.strerror or exc}", exit_code=2) from None
        except BaseException:
            os.close(fd)
            raise
        return self

    @staticmethod
    def _clear(out: Path) -> dict | None:
        """Remove what an earlier run wrote into ``out``; returns its manifest (None if there was none)."""
        try:
            old = read_manifest(out)
        except ResultsError:
            old = {"run_id": "?", "files": {}}
        names = set(RESULT_FILES) | {SUMMARY} | set(PLOT_FILES)
        if old:
            names |= {n for n in list(old.get("files", {})) + list(old.get("plots", {})) if _plain(n)}
        for n in sorted(names):
            p = out / n
            if p.is_file() or p.is_symlink():
                p.unlink()
        for p in out.glob(".*.tmp"):  # our atomic_write's temporaries from a killed run
            if p.name.startswith((".results.", ".summary.", ".manifest.")) or p.name[1:].split(".")[0] in \
                    {n.rsplit(".", 1)[0] for n in PLOT_FILES}:
                p.unlink(missing_ok=True)
        (out / MANIFEST).unlink(missing_ok=True)
        return old

    # ------------------------------------------------------------------ write
    def write(self, result, formats=("csv",), precision: int | None = None, checks=None) -> list[Path]:
        """Write ``result`` (its data files, summary.json, then the manifest); signals wait until done."""
        from . import interrupt
        from .output import DEFAULT_PRECISION, write_files

        rid = result.metadata.get("run_id")
        if isinstance(rid, str) and rid:  # the run's own id (the master's); the same run in two folders keeps it
            self.run_id = rid
        else:
            result.metadata["run_id"] = self.run_id
        with interrupt.deferred():
            paths = write_files(result, self.path, formats, precision or DEFAULT_PRECISION, checks)
            files = {p.name: file_digest(p) for p in paths}
            md = result.metadata
            self._write_manifest({
                "status": md.get("status", "ok"), "error": md.get("error"), "scenario": md.get("scenario"),
                "rows": int(len(result.time)), "signals": list(result.data),
                "t_first": float(result.time[0]) if len(result.time) else None,
                "t_last": float(result.time[-1]) if len(result.time) else None,
                "identity": md.get("identity"), "files": files, "plots": {}, "finished": now()})
        return paths

    def add_plots(self, paths) -> None:
        """Record PNGs drawn into this folder in the manifest (so a later run removes them)."""
        add_plots(self.path, paths)

    def _write_manifest(self, fields: dict) -> None:
        from .results import atomic_write

        m = {"schema": SCHEMA, "run_id": self.run_id, "started": self.started, **fields}
        self.manifest = m
        text = strict_json(m, indent=2)
        atomic_write(self.path / MANIFEST, lambda fh: fh.write(text))

    def release(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def _plain(name) -> bool:
    return isinstance(name, str) and name not in ("", ".", "..") and "/" not in name and "\\" not in name


def _short(identity: dict | None) -> dict | None:
    return None if identity is None else {k: v for k, v in identity.items() if k != "document"}


def add_plots(folder: Path, paths) -> None:
    """Add plot files to a finished folder's manifest (no-op for a folder without one)."""
    from .results import atomic_write

    folder = Path(folder)
    m = read_manifest(folder)
    if m is None or m.get("status") == "running":
        return
    plots = dict(m.get("plots") or {})
    for p in paths:
        p = Path(p)
        if p.parent.resolve() == folder.resolve() and p.is_file():
            plots[p.name] = file_digest(p)
    m["plots"] = plots
    text = strict_json(m, indent=2)
    atomic_write(folder / MANIFEST, lambda fh: fh.write(text))


def _lock_held(folder: Path) -> bool:
    import fcntl

    try:
        fd = os.open(folder / LOCK, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


def verify(folder) -> tuple[dict, Path]:
    """Prove ``folder`` holds one complete run; returns ``(manifest, results file to read)``.

    Raises :class:`ResultsError` naming the folder and the file for: no results at all, no
    manifest (an unfinished run, or a folder not written by cosim), a run still being written or
    never finished, a listed file missing, truncated or changed (size or SHA-256), a result file
    beside the manifest that the manifest does not list (left by another run).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ResultsError(f"{folder}: not a folder" if folder.exists() else f"{folder}: no such folder")
    m = read_manifest(folder)
    if m is None:
        present = [n for n in RESULT_FILES if (folder / n).is_file()]
        if not present:
            raise ResultsError(f"{folder}: no results.parquet, results.mat or results.csv (not a cosim run folder?)")
        raise ResultsError(f"{folder}: {present[0]} without {MANIFEST}: an unfinished run (killed while writing) "
                           f"or a folder not written by this cosim; run it again")
    rid = m["run_id"]
    if m.get("status") == "running":
        if _lock_held(folder):
            raise ResultsError(f"{folder}: run {rid[:12]} is still being written (pid {m.get('pid')})")
        raise ResultsError(f"{folder}: run {rid[:12]} started {m.get('started')} never finished "
                           f"(killed or crashed while running); its files are incomplete: run it again")
    files = m.get("files") or {}
    for name, d in files.items():
        p = folder / name
        if not _plain(name):
            raise ResultsError(f"{folder / MANIFEST}: malformed manifest (file name {name!r})")
        if not p.is_file():
            raise ResultsError(f"{p}: missing: run {rid[:12]} wrote it (deleted since?)")
        got = file_digest(p)
        if got["bytes"] != d.get("bytes"):
            raise ResultsError(f"{p}: {got['bytes']} bytes, run {rid[:12]} wrote {d.get('bytes')} "
                               f"(truncated or changed since)")
        if got["sha256"] != d.get("sha256"):
            raise ResultsError(f"{p}: changed since run {rid[:12]} wrote it (SHA-256 differs)")
    stale = [n for n in RESULT_FILES + (SUMMARY,) if (folder / n).is_file() and n not in files]
    if stale:
        raise ResultsError(f"{folder / stale[0]}: not part of run {rid[:12]} (left by another run?): "
                           f"the folder mixes two runs; run it again into an empty folder")
    chosen = next((folder / n for n in RESULT_FILES if n in files), None)
    if chosen is None:
        raise ResultsError(f"{folder}: run {rid[:12]} wrote no results file")
    if SUMMARY not in files:
        raise ResultsError(f"{folder}: run {rid[:12]} wrote no {SUMMARY}")
    return m, chosen


def safe_name(name, what: str = "name") -> str | None:
    """Why ``name`` cannot be a folder name of its own (it chooses a default output folder), or None if it can.

    A plain name: not empty, at most 128 characters, no path separator, not ``.`` or ``..``, no
    control characters, not starting with ``-`` or ``.``.
    """
    if not isinstance(name, str) or not name.strip():
        return f"{what}: must be a non-empty folder name, got {name!r}"
    shown = name if len(name) <= 80 else name[:77] + "..."
    if len(name) > 128:
        return f"{what}: at most 128 characters (it names the output folder), got {len(name)}: {shown!r}"
    if "/" in name or "\\" in name or name in (".", "..") or name.startswith((".", "-")):
        return (f"{what}: {shown!r} would choose an output folder outside results/ (a path, '..' or a leading "
                f"'.' or '-'); use a plain name, or give the folder with --out")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        return f"{what}: {shown!r} holds control characters; use a plain name"
    return None


def default_folder(name: str, file=None, root: str | Path = "results") -> Path:
    """``results/<name>``, the default output folder of a run; an unsafe ``name`` is a located
    :class:`~cosim.errors.ScenarioError` (exit 2) before anything runs."""
    from ..errors import Problem, ScenarioError

    why = safe_name(name)
    if why:
        raise ScenarioError([Problem(why, str(file) if file else None, None, "name")])
    return Path(root) / name
