"""All file reading and writing of run folders: stage tables (Parquet + CSV) and ``summary.json``.

Every file is written to a temporary file in the same folder and renamed into place, so an
interrupted run never leaves a half-written table.

**Generations.** A step's outputs (tables, JSON, plots and its ``summary.json`` entries) are one
:class:`Generation`: written into a hidden folder ``.gen-ID`` of the run folder, then committed by
writing the journal ``.commit-ID.json`` (the commit point, itself atomic) and moving each file into
place. :func:`recover`, called before a run folder is read or written, finishes a committed
generation a kill interrupted (roll forward) and removes the debris of an uncommitted one (``.gen-*``,
``.*.tmp``, ``.probe-*``), so a reader sees the old generation or the new one, never a mix. Writers
hold an exclusive lock on the run folder (``flock`` on the folder itself; released by the kernel
if the process dies) while they commit or recover, and a generation being written holds one on
its own ``.gen-ID`` folder for its whole life, so that recovery leaves a live generation alone
(a long one, such as the main job's finalists, is written while its DDPs run). A generation may
hold a folder (``finalists/``): it replaces the folder of that name whole.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Callable

import pandas as pd

from splitsearch.design.codes import code_id
from splitsearch.errors import InputTableError, OutputError

SUMMARY = "summary.json"


def prepare_run_dir(run_dir: Path) -> Path:
    """Create the run folder if needed and check it can be written; raise :class:`OutputError`.
    The debris of an interrupted run is cleaned (:func:`recover`)."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=run_dir, prefix=".probe-", delete=True):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write to run folder {str(run_dir)!r}: {exc.strerror or exc}") from None
    recover(run_dir)
    return run_dir


DEBRIS_PREFIXES = (".gen-", ".probe-", ".commit-")


@contextlib.contextmanager
def _locked(run_dir: Path, wait: bool = True):
    """An exclusive ``flock`` on a folder (the run folder, or a live generation's); yields False when ``wait`` is off and another
    process holds it (a writer that is committing: it cleans up itself)."""
    fd = os.open(run_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)  # releases the lock


LOCK_FILE = ".lock"  # the main job's lock (sole_writer); kept between runs, never debris


@contextlib.contextmanager
def sole_writer(run_dir: Path, what: str, lock: str = LOCK_FILE, instead: str = "give this one another folder ([run] dir)"):
    """Refuse a second ``what`` (a main job, a sweep) on the run folder while one runs, with an
    :class:`OutputError` saying to wait or do ``instead``: an exclusive, non-blocking ``flock`` on
    ``RUN/<lock>``, released by the kernel when the process ends however it ends. The file stays
    (unlinking a lock file races with its next user)."""
    try:
        fd = os.open(Path(run_dir) / lock, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise OutputError(f"cannot write to run folder {str(run_dir)!r}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"run folder {str(run_dir)!r} is in use by another {what}; wait for it or {instead}") from None
        yield
    finally:
        os.close(fd)


def recover(run_dir: Path) -> None:
    """Finish every committed generation a kill interrupted and remove the debris of uncommitted
    ones; best effort on a folder that cannot be written (a reader of a read-only copy)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return
    try:
        with _locked(run_dir, wait=False) as mine:
            if mine:
                _recover_locked(run_dir)
    except OSError:
        pass


def _in_use(folder: Path) -> bool:
    """Whether a live generation (of this process or another) holds ``folder`` (:func:`_locked`)."""
    try:
        with _locked(folder, wait=False) as mine:
            return not mine
    except OSError:  # gone meanwhile
        return False


def _recover_locked(run_dir: Path) -> None:
    for journal in sorted(run_dir.glob(".commit-*.json")):
        try:
            names = json.loads(journal.read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            names = None  # a journal is written atomically: unreadable means not ours
        if names is not None:
            names = _plain_names(names)
            _move_into_place(run_dir / f".gen-{journal.name[len('.commit-'):-len('.json')]}", run_dir, names, _removals(journal))
        journal.unlink(missing_ok=True)
    for path in run_dir.iterdir():
        name = path.name
        if name.startswith(DEBRIS_PREFIXES) or (name.startswith(".") and ".tmp" in name):
            if path.is_dir() and not path.is_symlink():
                if not _in_use(path):
                    shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)


def _plain_names(names) -> list[str]:
    """The entries of a journal's list that are plain file names in the run folder (a tampered
    journal naming '../../victim.txt' used to move that file out of the folder)."""
    if not isinstance(names, list):
        return []
    return [n for n in names if isinstance(n, str) and "/" not in n and "\\" not in n and "\0" not in n and n not in ("", ".", "..")]


def _removals(journal: Path) -> list[str]:
    try:
        names = json.loads(journal.read_text()).get("remove", [])
    except (OSError, ValueError, AttributeError):
        return []
    return _plain_names(names)


def _move_into_place(folder: Path, run_dir: Path, names: list[str], remove: list[str] = ()) -> None:
    for name in names:
        source = folder / name
        if source.is_dir() and not source.is_symlink():
            _replace_folder(source, run_dir / name, folder)
        elif source.exists():
            os.replace(source, run_dir / name)
    for name in remove:  # the earlier generation's files this one replaces (Generation.remove)
        if name not in names:
            _delete(run_dir / name)
    shutil.rmtree(folder, ignore_errors=True)


def _replace_folder(source: Path, target: Path, folder: Path) -> None:
    """Put the folder ``source`` in the place of ``target``: the old one is first renamed to debris
    of this generation (``.gen-ID.old-NAME``), so a kill at any point leaves one whole folder there
    or none, and the roll forward of the journal finishes the move."""
    old = folder.with_name(f"{folder.name}.old-{target.name}")
    shutil.rmtree(old, ignore_errors=True)
    if target.is_dir() and not target.is_symlink():
        os.rename(target, old)
    else:
        target.unlink(missing_ok=True)
    os.rename(source, target)
    shutil.rmtree(old, ignore_errors=True)


def _delete(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


class Generation:
    """One step's outputs, committed together (module docstring). Use as a context manager::

        with Generation(run_dir) as gen:
            gen.write_table(table, "rank")
            gen.update_summary("rank", info)
            plot_funnel(rows, gen.folder / "funnel.png")
        # committed here; on an exception nothing of it is visible

    ``folder`` is where this generation's files are written (final names; a sub-folder is moved
    into place whole); ``summary()`` is ``summary.json`` as it will be after the commit. The
    generation's own folder is locked from entry to exit, so it may stay open through a long
    computation (other processes' recovery leaves it alone); the run folder's lock is taken only
    to commit.
    """

    def __init__(self, run_dir: Path):
        self.run_dir = prepare_run_dir(run_dir)
        self.id = uuid.uuid4().hex[:12]
        self.folder = self.run_dir / f".gen-{self.id}"
        self._summary: dict = {}
        self._remove: set[str] = set()
        self._drop: set[str] = set()

    def __enter__(self) -> "Generation":
        try:
            self.folder.mkdir()
            self._held = contextlib.ExitStack()
            self._held.enter_context(_locked(self.folder))  # until exit: no one's recover removes our folder
        except OSError as exc:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise OutputError(f"cannot write to run folder {str(self.run_dir)!r}: {exc.strerror or exc}") from None
        return self

    def __exit__(self, kind, exc, tb) -> None:
        try:
            if kind is None:
                with _locked(self.run_dir):
                    self.commit()
            else:
                shutil.rmtree(self.folder, ignore_errors=True)
        finally:
            self._held.close()

    def path(self, name: str) -> Path:
        """Where ``name`` will be after the commit."""
        return self.run_dir / name

    def write_table(self, frame: pd.DataFrame, name: str) -> list[Path]:
        _write_files(self.folder, name, [("parquet", lambda p: frame.to_parquet(p, index=False)), ("csv", lambda p: frame.to_csv(p, index=False))])
        return [self.path(f"{name}.parquet"), self.path(f"{name}.csv")]

    def write_frame(self, frame: pd.DataFrame, name: str) -> Path:
        _write_files(self.folder, name, [("parquet", lambda p: frame.to_parquet(p, index=False))])
        return self.path(f"{name}.parquet")

    def write_json(self, data: dict, name: str) -> Path:
        text = json_text(data)
        _write_files(self.folder, name, [("json", lambda p: p.write_text(text))])
        return self.path(f"{name}.json")

    def update_summary(self, key: str, value: dict) -> None:
        self._summary[key] = value

    def summary(self) -> dict:
        old = {k: v for k, v in _read_summary_file(self.run_dir).items() if k not in self._drop}
        return {**old, **self._summary}

    def remove(self, names, summary_keys=()) -> None:
        """Files of the run folder (names, no paths) and ``summary.json`` entries that belong to an
        earlier generation this one replaces: removed at the commit, after the new files are in
        place (a file this generation writes is kept). The journal lists them, so an interrupted
        commit rolls forward to the new set; before the commit point the old set stays whole."""
        self._remove.update(n for n in names if (self.run_dir / n).is_file() or (self.run_dir / n).is_dir())
        old = _read_summary_file(self.run_dir) if summary_keys else {}
        self._drop.update(k for k in summary_keys if k not in self._summary and k in old)

    def commit(self) -> list[Path]:
        """Write the journal (the commit point) and move every file into place, under the folder's lock.
        A failure before the journal leaves the earlier generation whole (and this one is dropped);
        after it, this generation's files stay for :func:`recover` to finish the move."""
        committed = False
        try:
            if self._summary or self._drop:
                summary = self.summary()
                if summary:
                    (self.folder / SUMMARY).write_text(json_text(summary))
                else:  # every entry dropped: no summary at all
                    self._remove.add(SUMMARY)
            names = sorted(p.name for p in self.folder.iterdir())
            for name in names:  # before the commit point: a file cannot replace a folder (a move would fail half-way)
                target = self.run_dir / name
                if target.is_dir() and not target.is_symlink() and not (self.folder / name).is_dir():
                    raise OutputError(f"cannot write {str(target)!r}: it is a folder; move it away and run again")
            remove = sorted(self._remove - set(names))
            journal = self.run_dir / f".commit-{self.id}.json"
            _atomic_write(journal, lambda p: p.write_text(json.dumps({"files": names, "remove": remove})))
            committed = True
            _move_into_place(self.folder, self.run_dir, names, remove)
            journal.unlink(missing_ok=True)
        except OSError as exc:
            if not committed:
                shutil.rmtree(self.folder, ignore_errors=True)
            if isinstance(exc, OutputError):
                raise
            raise OutputError(f"cannot write to run folder {str(self.run_dir)!r}: {exc.strerror or exc}") from None
        return [self.path(n) for n in names]


def _write_files(folder: Path, name: str, writers) -> None:
    try:
        for suffix, write in writers:
            write(folder / f"{name}.{suffix}")
    except OSError as exc:
        raise OutputError(f"cannot write {name} in {str(folder.parent)!r}: {exc.strerror or exc}") from None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_plot_path(path: Path) -> Path:
    """A PNG file path that is not a folder; raise :class:`OutputError` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"--out {str(path)!r} is a folder; give a file name such as {str(path / 'show.png')!r}")
    if path.suffix.lower() != ".png":
        raise OutputError(f"--out {str(path)!r}: must end in .png")
    return path


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs follow the umask like any file
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(frame: pd.DataFrame, run_dir: Path, name: str) -> list[Path]:
    """Write ``name.parquet`` and ``name.csv`` atomically; return their paths."""
    run_dir = prepare_run_dir(run_dir)
    parquet, csv = run_dir / f"{name}.parquet", run_dir / f"{name}.csv"
    try:
        _atomic_write(parquet, lambda p: frame.to_parquet(p, index=False))
        _atomic_write(csv, lambda p: frame.to_csv(p, index=False))
    except OSError as exc:
        raise OutputError(f"cannot write {name} tables in {str(run_dir)!r}: {exc.strerror or exc}") from None
    return [parquet, csv]


def read_table(run_dir: Path, name: str, hint: str = "", columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """Read ``name.parquet`` from a run folder; raise :class:`InputTableError` if it is missing,
    unreadable, lacks one of ``columns``, has a ``passed`` column that is not boolean, or repeats a
    ``design_id``."""
    recover(run_dir)
    path = Path(run_dir) / f"{name}.parquet"
    if not path.is_file():
        raise InputTableError(f"missing input table {str(path)!r}{'; ' + hint if hint else ''}")
    try:
        frame = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise InputTableError(f"cannot read input table {str(path)!r}: {exc}") from None
    _check_table(frame, path, columns)
    return frame


def _check_table(frame: pd.DataFrame, path: Path, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise InputTableError(f"input table {str(path)!r} lacks column(s) {', '.join(missing)} (has {', '.join(map(str, frame.columns))})")
    if "passed" in frame.columns and not pd.api.types.is_bool_dtype(frame["passed"]):
        raise InputTableError(f"input table {str(path)!r}: column 'passed' must be boolean, got {frame['passed'].dtype}")
    if "design_id" in frame.columns and frame["design_id"].duplicated().any():
        dup = frame.loc[frame["design_id"].duplicated(), "design_id"].iloc[0]
        n = int(frame["design_id"].duplicated().sum())
        raise InputTableError(f"input table {str(path)!r}: {n} duplicated row(s) (design_id {dup!r} repeats); rerun the stage that wrote it")
    if "design_id" in frame.columns and "design" in frame.columns:  # each row's id is its code's hash, so a design is held once and a tampered row is refused
        for i, (did, code) in enumerate(zip(frame["design_id"], frame["design"])):
            if not isinstance(code, str) or did != code_id(code):
                raise InputTableError(f"input table {str(path)!r} row {i}: design_id {did!r} is not the id of design {code!r} "
                                      f"({code_id(code) if isinstance(code, str) else 'no code'}); rerun the stage that wrote it")


def read_summary(run_dir: Path) -> dict:
    """``summary.json`` of a run folder (after :func:`recover`); {} if there is none."""
    recover(run_dir)
    return _read_summary_file(run_dir)


def _read_summary_file(run_dir: Path) -> dict:
    path = Path(run_dir) / SUMMARY
    if not path.is_file():
        return {}
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):  # unreadable, not UTF-8 (UnicodeDecodeError) or not JSON: as absent, rewritten whole by the next stage
        return {}
    return summary if isinstance(summary, dict) else {}


def update_summary(run_dir: Path, key: str, value: dict) -> Path:
    """Set ``summary[key] = value`` in ``summary.json``, keeping what earlier stages wrote."""
    run_dir = prepare_run_dir(run_dir)
    summary = read_summary(run_dir)
    summary[key] = value
    path = run_dir / SUMMARY
    text = json_text(summary)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def write_json(data: dict, run_dir: Path, name: str) -> Path:
    """Write ``name.json`` atomically, as strict JSON: see :func:`json_text`."""
    run_dir = prepare_run_dir(run_dir)
    path = run_dir / f"{name}.json"
    text = json_text(data)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def write_text(text: str, path: Path) -> Path:
    """Write a text file (a report) atomically."""
    path = Path(path)
    prepare_run_dir(path.parent)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def json_text(data: dict) -> str:
    """Strict JSON (no ``NaN``/``Infinity``, which JSON does not have): a non-finite number is written
    as ``null`` and listed with its value under ``"null_fields"`` (e.g. mpg when no fuel was burned)."""
    nulls: dict[str, str] = {}
    clean = _finite(json.loads(json.dumps(data, default=json_default)), "", nulls)
    if nulls:
        clean["null_fields"] = {k: f"{v}: not a finite number (for example mpg when no fuel was burned)" for k, v in nulls.items()}
    return json.dumps(clean, indent=2, allow_nan=False) + "\n"


def _finite(value, where: str, nulls: dict):
    if isinstance(value, float) and not math.isfinite(value):
        nulls[where] = str(value)
        return None
    if isinstance(value, dict):
        return {k: _finite(v, f"{where}.{k}" if where else str(k), nulls) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v, f"{where}[{i}]", nulls) for i, v in enumerate(value)]
    return value


def write_frame(frame: pd.DataFrame, run_dir: Path, name: str) -> Path:
    """Write one Parquet file atomically (time series)."""
    run_dir = prepare_run_dir(run_dir)
    path = run_dir / f"{name}.parquet"
    _atomic_write(path, lambda p: frame.to_parquet(p, index=False))
    return path


def json_default(value):
    """``json.dumps``'s ``default`` for numpy scalars and arrays."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
