"""The output folder of a command: checked before any work, filled whole or not at all, with a manifest.

:func:`run_folder` is used by every command that writes results:

1. ``--out`` is checked first, before anything is solved: it must not be a file, lie under a file or
   be unwritable, and an existing folder that holds anything is refused unless ``force`` (and even
   then unless it holds a manifest, i.e. is an earlier run's folder: ``--force`` never deletes a
   folder safeopt did not write, such as the data);
2. the command writes into a fresh hidden staging folder beside ``--out``
   (``.NAME.partial-XXXX``);
3. on success the run manifest ``run.json`` is written into it (atomically) and the staging folder
   replaces ``--out`` by two renames; on an error or Ctrl-C it is deleted and ``--out`` is left as it
   was (a SIGTERM too: it exits with code 143 after the clean-up). So ``--out`` holds one run's files,
   never a mix of two.

The manifest records the safeopt version, the git commit of the checkout (if any), the command line,
the parsed arguments, the seeds, the checksums of the data read, the files written, and the start and
end time (UTC).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, is_dataclass
from datetime import datetime, timezone
from pathlib import Path

from safeopt.errors import ModelError

__all__ = ["MANIFEST", "RunFolder", "check_out", "run_folder", "git_commit", "run_experiment", "run_command", "say"]

MANIFEST = "run.json"


@dataclass
class RunFolder:
    """Where a command writes (``path``, the staging folder) and what its manifest will record.

    ``final``: the ``--out`` folder the run becomes; ``previous``: ``--out`` as it was before the run
    (an earlier run's files, e.g. a network to reuse) or None; ``record``: extra manifest entries
    (for example ``data_checksums``), filled by the command.
    """

    path: Path
    final: Path
    previous: Path | None
    record: dict = field(default_factory=dict)


def check_out(out: str | os.PathLike, *, force: bool) -> Path:
    """Check ``--out`` before any work; returns it as an absolute path.

    Raises
    ------
    ModelError
        If ``out`` is a file, lies under a file, or is a folder that holds files, unless ``force`` and
        they are an earlier run's (the folder holds :data:`MANIFEST`).
    """
    out = Path(out).absolute()
    if out.is_symlink():  # replace the folder it points to, not the link
        out = out.resolve()
    if out.exists() and not out.is_dir():
        raise ModelError(f"--out {out} is a file; give a folder (it is created if missing)")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ModelError(f"--out {out} lies under {parent}, which is a file; give another folder")
            break
    entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
    if entries and not force:
        raise ModelError(f"--out {out} already holds files ({shown}); pass --force to replace them with this "
                         "run's results, or choose an empty or new folder")
    if entries and MANIFEST not in entries:
        # --force deletes the folder's files: only ever those of an earlier safeopt run
        raise ModelError(f"--out {out} holds files ({shown}) but no {MANIFEST}, so it is not the folder of an "
                         "earlier safeopt run and --force will not replace it; choose an empty or new folder, or "
                         "delete it yourself")
    return out


def git_commit() -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout safeopt runs from."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=False)
        if sha.returncode != 0:
            return {"commit": None, "dirty": None}
        status = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
    return {"commit": sha.stdout.strip(), "dirty": dirty}


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _manifest(run: RunFolder, *, command: str, args, argv, started: float) -> dict:
    from safeopt import __version__

    fields = asdict(args) if is_dataclass(args) else vars(args)  # a config or the parsed arguments
    arguments = {k: v for k, v in fields.items() if k not in ("func", "argv")}
    files = sorted(str(p.relative_to(run.path)) for p in run.path.rglob("*") if p.is_file())
    return _jsonable({
        "format": "safeopt-run-1",
        "command": command,
        "argv": list(argv) if argv is not None else sys.argv[1:],
        "arguments": arguments,
        "seeds": {k: v for k, v in arguments.items() if "seed" in k},
        "safeopt_version": __version__,
        "git": git_commit(),
        "python": sys.version.split()[0],
        "started_utc": datetime.fromtimestamp(started, timezone.utc).isoformat(timespec="seconds"),
        "finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "seconds": round(time.time() - started, 3),
        "files": files,
        **run.record,
    })


def _swap(staging: Path, final: Path) -> None:
    """Make ``staging`` the folder ``final`` (the old ``final``, if any, is deleted)."""
    if not final.exists():
        os.rename(staging, final)
        return
    old = final.parent / f".{final.name}.old-{os.getpid()}-{time.time_ns()}"
    try:
        os.rename(final, old)
        os.rename(staging, final)
    except BaseException:  # Ctrl-C or an error between the renames: put the earlier run back
        if old.exists() and not final.exists():
            os.rename(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def run_folder(out: str | os.PathLike, *, force: bool, command: str, args, argv=None,
               previous: str | os.PathLike | None = None) -> Iterator[RunFolder]:
    """Check ``out``, yield a :class:`RunFolder` to write into, then make it ``out``; see the module docstring.

    ``args``: the parsed arguments (recorded); ``argv``: the command line (default ``sys.argv[1:]``);
    ``previous``: where an earlier run's files may be read from (default: ``out`` itself).

    Raises
    ------
    ModelError
        If ``out`` is not usable (see :func:`check_out`) or no folder can be created beside it.
    """
    final = check_out(out, force=force)
    started = time.time()
    # a SIGTERM (`timeout`, a job scheduler) unwinds like Ctrl-C, so the staging folder is removed too;
    # the handler is in place before the folder exists, so that no SIGTERM can leave it behind
    main_thread = threading.current_thread() is threading.main_thread()
    handler = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    staging = None
    try:  # from the staging folder's creation on: a Ctrl-C or SIGTERM at any point removes it
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.partial-"))
        except OSError as exc:
            raise ModelError(f"--out {final}: cannot write there ({exc.strerror or exc}); choose a writable "
                             "folder") from exc
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(staging, 0o777 & ~umask)  # mkdtemp's 0700 would become --out's mode
        except OSError as exc:
            raise ModelError(f"--out {final}: cannot write there ({exc.strerror or exc}); choose a writable "
                             "folder") from exc
        prev = Path(previous) if previous is not None else final
        run = RunFolder(path=staging, final=final, previous=prev if prev.is_dir() else None)
        yield run
        from safeopt.files import write_text_atomic

        manifest = _manifest(run, command=command, args=args, argv=argv, started=started)
        write_text_atomic(staging / MANIFEST, json.dumps(manifest, indent=2) + "\n")
        _swap(staging, final)
    finally:
        if staging is not None and staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
        if main_thread and handler is not None:  # None: a handler not set from Python, left alone
            signal.signal(signal.SIGTERM, handler)


def _terminate(signum, frame):
    raise SystemExit(128 + signum)


def run_experiment(experiment: Callable[[RunFolder], object], *, out, force: bool, command: str, args,
                   argv=None, previous=None, shown: Path | None = None) -> int:
    """Run one experiment into ``out`` and print its report: the one path from a config to the files.

    ``experiment(folder)`` computes and returns a :class:`~safeopt.experiments.report.Report` (it may
    read ``folder.previous``, an earlier run's files); the report is written into the staging folder
    (:func:`~safeopt.experiments.report.write_report`, a line per figure), its ``record`` goes into the
    manifest, and once the folder has replaced ``out`` its ``printed`` text and where the results are
    are printed (``shown``: the folder to name instead of ``out``, for a stage of ``reproduce`` whose
    ``out`` is inside a staging folder). ``args`` (the parsed arguments or the config) is recorded in
    the manifest. Returns 0.
    """
    from safeopt.experiments.report import write_report

    with run_folder(out, force=force, command=command, args=args, argv=argv, previous=previous) as folder:
        report = experiment(folder)
        write_report(report, folder.path, log=say)
        folder.record.update(report.record)
        say(f"finishing: the run manifest ({MANIFEST}) and the results folder")
    if report.printed:
        print(report.printed)
    names = [*report.texts, *report.tables][:4]
    print(f"results in {shown or folder.final}/ ({', '.join([*names, MANIFEST])})")
    return 0


def run_command(args, command: str, experiment: Callable[[RunFolder], object]) -> int:
    """:func:`run_experiment` for a command's parsed ``args`` (its ``--out``, ``--force`` and command line)."""
    return run_experiment(experiment, out=args.out, force=args.force, command=command, args=args,
                          argv=getattr(args, "argv", None))


def say(line: str) -> None:
    """A progress line of a command, printed at once (the experiments' ``log``)."""
    print(line, flush=True)
