"""A fit's run folder (``runs/<name>/version_k``): its record, its checkpoints, and which run is the latest.

A fit writes ``run.json`` into its folder when it starts, before the first epoch::

    {"started": "2026-12-15T18:02:03.123456+00:00", "command": "python -m graphmatic_pl fit ...",
     "from_checkpoint": null, "resumed": []}

A resume in place (``fit --ckpt_path .../version_k/checkpoints/last.ckpt``, or ``--ckpt_path last``) keeps
``started`` and appends ``{"at", "command", "from_checkpoint"}`` to ``resumed``: it is the same fit, started
again. Any other fit into a folder starts the record anew. The *most recent fit* is the one launched last:
the latest of its start and its resumes, a time the fit itself wrote, not the time of a file (a checkpoint's
modification time is that of the last improvement of the loss). Folders from before these records exist
rank below every recorded fit, among themselves by their newest checkpoint file.

A folder is a *fit's folder* when it has a ``run.json`` or a checkpoint.

**What a fit wrote belongs to the fit.** Its ``config.yaml``, ``hparams.yaml``, ``run.json``, TensorBoard events
and ``checkpoints/`` are written by ``fit`` alone (a resume in place included) and by no other command. Whatever
a later command derives from a fit goes into a subfolder of the fit's folder named after what made it
(:data:`DERIVED`), created when first needed:

* ``eval/<command>-<split>/``: ``test``, ``validate`` and ``predict`` of one of the fit's checkpoints, the test
  after ``fit`` (``--test_after_fit``) included: the evaluation's ``metrics.json``, ``predictions.parquet``,
  ``config.yaml``, ``hparams.yaml`` and events (``eval/test-extrapolation/``; ``-distilled`` appended under
  ``--distilled``: ``eval/test-extrapolation-distilled/``), whatever the logger's ``save_dir``, ``name`` and
  ``version`` say. A later evaluation of the same command and split replaces it.
* ``distilled/``: ``distill``'s ``distilled.json``, ``distilled.md`` and its progress file.
* ``analysis/``: ``analyze``'s figures, ``analysis.json`` and events, in the folder whose ``predictions.parquet``
  it read (``eval/test-extrapolation/analysis/``; ``analysis/`` of the fit's folder itself only for a fit of an
  earlier release, which kept its test's ``predictions.parquet`` beside its own files).

An evaluation of a checkpoint that is no fit's (a file outside a fit's ``checkpoints/``) writes where its logger
says, and nothing may write into the part of a fit's folder outside :data:`DERIVED` (:func:`fit_owning`):
``test``, ``validate`` and ``predict`` refuse such a logger folder, ``solve`` such an ``--output``.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch

from graphmatic_pl._compat import checkpoint_callback_state
from graphmatic_pl.data.storage import write_json
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.metrics.report import PREDICTIONS

__all__ = ["RECORD", "EVALUATIONS", "DISTILLATION", "ANALYSIS", "DERIVED", "record_fit_start", "fit_record",
           "is_fit_folder", "checkpoints", "best_checkpoint", "most_recent_fit", "why_most_recent", "version_number",
           "evaluation_folder", "fit_of_checkpoint", "fit_owning", "evaluation_file", "predictions_folder"]

RECORD = "run.json"
LAST = "last.ckpt"
#: The subfolders of a fit's folder that later commands write into (see the module docstring).
EVALUATIONS = "eval"
DISTILLATION = "distilled"
ANALYSIS = "analysis"  # graphmatic_pl.analyze.ANALYSIS (a room beside this one: not imported)
DERIVED = (EVALUATIONS, DISTILLATION, ANALYSIS)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def record_fit_start(folder: Path, command: Sequence[str], from_checkpoint: str | Path | None = None) -> dict:
    """Write (or, for a resume in place, extend) the ``run.json`` of a fit starting in ``folder``.

    Args:
        folder: the fit's log folder (``trainer.log_dir``).
        command: the fit's arguments after ``python -m graphmatic_pl`` (``["fit", "--config", ...]``).
        from_checkpoint: the ``--ckpt_path`` it starts from; a ``last.ckpt`` in ``folder/checkpoints`` makes
            it a resume in place (default: ``None``, a fit from scratch).

    Returns:
        The record as written.
    """
    folder = Path(folder)
    line = shlex.join(["python", "-m", "graphmatic_pl", *command])
    ckpt = str(from_checkpoint) if from_checkpoint is not None else None
    record = fit_record(folder)
    in_place = (ckpt is not None and record is not None
                and Path(ckpt).resolve().parent == (folder / "checkpoints").resolve())
    if in_place:
        record.setdefault("resumed", []).append({"at": _now(), "command": line, "from_checkpoint": ckpt})
    else:
        record = {"started": _now(), "command": line, "from_checkpoint": ckpt, "resumed": []}
    folder.mkdir(parents=True, exist_ok=True)
    write_json(record, folder / RECORD)
    return record


def fit_record(folder: Path) -> dict | None:
    """The ``run.json`` of a run folder, or ``None`` where it has none (or an unreadable one)."""
    try:
        record = json.loads((Path(folder) / RECORD).read_text())
        datetime.fromisoformat(record["started"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return record if isinstance(record, dict) else None


def checkpoints(folder: Path) -> list[Path]:
    """The ``*.ckpt`` files of a run folder's ``checkpoints/``, sorted by name."""
    return sorted((Path(folder) / "checkpoints").glob("*.ckpt"))


def is_fit_folder(folder: Path) -> bool:
    """Whether ``folder`` is a fit's run folder: it has a ``run.json`` or a checkpoint."""
    return (Path(folder) / RECORD).is_file() or bool(checkpoints(folder))


def version_number(folder: Path) -> int:
    """``k`` of a ``version_k`` folder, ``-1`` for other names."""
    try:
        return int(Path(folder).name.rsplit("_", 1)[1])
    except (IndexError, ValueError):
        return -1


def best_checkpoint(folder: Path) -> Path:
    """The checkpoint an evaluation of a run folder uses: its ``best-*.ckpt`` (the one the monitored
    ``ModelCheckpoint`` names in ``last.ckpt``, if several), else its ``last.ckpt``.

    Raises:
        FileNotFoundError: the folder has no checkpoint.
    """
    folder = Path(folder)
    found = checkpoints(folder)
    if not found:
        raise FileNotFoundError(f"{folder}/checkpoints has no *.ckpt")
    best = [c for c in found if c.name.startswith("best")]
    last = folder / "checkpoints" / LAST
    if len(best) > 1 and last.is_file():
        state = torch.load(last, map_location="cpu", weights_only=True)
        named = Path(str(checkpoint_callback_state(state).get("best_model_path", ""))).name
        best = [c for c in best if c.name == named] or best
    if best:
        return max(best, key=lambda c: c.stat().st_mtime)
    return last if last.is_file() else found[-1]


def _launches(record: dict) -> list[tuple[datetime, str]]:
    launches = [(datetime.fromisoformat(record["started"]), "started")]
    for resume in record.get("resumed") or []:
        try:
            launches.append((datetime.fromisoformat(resume["at"]), "resumed"))
        except (KeyError, TypeError, ValueError):
            continue
    return launches


def _rank(folder: Path) -> tuple[Any, ...]:
    record = fit_record(folder)
    if record is not None:
        return (1, max(_launches(record))[0].timestamp(), version_number(folder))
    return (0, max((c.stat().st_mtime for c in checkpoints(folder)), default=0.0), version_number(folder))


def most_recent_fit(folders: Sequence[Path]) -> Path | None:
    """Of the run folders with a checkpoint, the fit launched last (see the module docstring); ``None`` if
    none has a checkpoint. Ties go to the higher ``version_k``."""
    candidates = [Path(f) for f in folders if checkpoints(f)]
    return max(candidates, key=_rank) if candidates else None


def _utc(moment: datetime) -> str:
    return moment.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def why_most_recent(folder: Path) -> str:
    """Why :func:`most_recent_fit` ranks ``folder`` where it does, for the user: ``most recent fit: started
    2026-12-15 18:02:03 UTC`` (or ``resumed ...``)."""
    record = fit_record(folder)
    if record is None:
        newest = max(checkpoints(folder), key=lambda c: c.stat().st_mtime)
        return (f"no {RECORD} (a fit from before run records): ranked by its newest checkpoint file, "
                f"{newest.name}, written {_utc(datetime.fromtimestamp(newest.stat().st_mtime, UTC))}")
    moment, kind = max(_launches(record))
    return f"most recent fit: {kind} {_utc(moment)}"


def evaluation_folder(fit: Path, command: str, split: str, distilled: bool = False, composed: bool = False) -> Path:
    """Where ``command`` (``test``, ``validate``, ``predict``) of a checkpoint of the fit in ``fit`` writes:
    ``<fit>/eval/<command>-<split>`` (``-distilled`` appended for a distilled layer, ``-composed`` for its composed
    IK expressions)."""
    suffix = "-composed" if composed else "-distilled" if distilled else ""
    return Path(fit) / EVALUATIONS / f"{command}-{split}{suffix}"


def fit_of_checkpoint(ckpt: str | Path) -> Path | None:
    """The fit's folder a checkpoint file belongs to (``<fit>/checkpoints/*.ckpt``), or ``None`` for a file that
    is no fit's."""
    path = Path(ckpt)
    folder = path.parent.parent
    return folder if path.parent.name == "checkpoints" and is_fit_folder(folder) else None


def fit_owning(path: str | Path) -> Path | None:
    """The fit's folder whose own part holds ``path`` (the folder itself, or anything in it outside its
    :data:`DERIVED` subfolders), or ``None`` where writing ``path`` cannot touch what a fit wrote."""
    target = Path(path).resolve()
    for folder in (target, *target.parents):
        if is_fit_folder(folder):
            inside = target.relative_to(folder).parts
            if not inside or inside[0] not in DERIVED:
                return folder
            return None  # within a derived subfolder: no fit further up owns it either
    return None


def evaluation_file(fit: Path, name: str, split: str = "extrapolation", command: str = "test") -> Path:
    """A file of an evaluation of the fit in ``fit`` (``metrics.json``, ``predictions.parquet``):
    ``<fit>/eval/<command>-<split>/<name>``, or, where only that exists, the same file of a fit of an earlier
    release, whose after-fit test wrote it into the fit's folder itself."""
    path = evaluation_folder(fit, command, split) / name
    old = Path(fit) / name
    return old if not path.is_file() and old.is_file() else path


def predictions_folder(folder: Path) -> Path:
    """The folder whose ``predictions.parquet`` ``analyze FOLDER`` reads: ``folder`` where it holds one, else, for a
    fit's folder, its one evaluation that does (``<fit>/eval/*/predictions.parquet``).

    Raises:
        UserInputError: ``folder`` is not a folder, or holds no predictions, or is a fit's folder with several
            evaluations that do (it names them).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError(f"analyze: '{folder}' is not a folder; expected an evaluation's folder with {PREDICTIONS}")
    if (folder / PREDICTIONS).is_file():
        return folder
    found = sorted(p.parent for p in (folder / EVALUATIONS).glob(f"*/{PREDICTIONS}")) if is_fit_folder(folder) else []
    if len(found) == 1:
        return found[0]
    if found:
        raise UserInputError(f"analyze: '{folder}' is a fit's folder with {len(found)} evaluations; pass one of "
                             + ", ".join(f"'{f}'" for f in found))
    raise UserInputError(f"analyze: '{folder}' has no {PREDICTIONS}; run 'test' (or 'predict') first, which writes "
                         f"it to <fit>/{EVALUATIONS}/<command>-<split>/")
