"""Run folders: the fit's record, the most recent fit, the checkpoint an evaluation uses (hand-built folders)."""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime, timedelta
from pathlib import Path

import torch

from graphmatic_pl.run_folder import (
    best_checkpoint,
    fit_record,
    is_fit_folder,
    most_recent_fit,
    record_fit_start,
    why_most_recent,
)

MONITORED = ("ModelCheckpoint{'monitor': 'early_stop/loss', 'mode': 'min', 'every_n_train_steps': 0, "
             "'every_n_epochs': 1, 'train_time_interval': None}")
UNMONITORED = MONITORED.replace("'early_stop/loss'", "None")
T0 = datetime(2026, 12, 15, 18, 2, 3, tzinfo=UTC)


def run(root: Path, name: str, *ckpts: str, started: datetime | None = None, resumed: tuple = (),
        mtime: float | None = None) -> Path:
    folder = root / name
    (folder / "checkpoints").mkdir(parents=True)
    for ckpt in ckpts:
        (folder / "checkpoints" / ckpt).write_bytes(b"")
        if mtime is not None:
            os.utime(folder / "checkpoints" / ckpt, (mtime, mtime))
    if started is not None:
        record = {"started": started.isoformat(), "command": "python -m graphmatic_pl fit", "from_checkpoint": None,
                  "resumed": [{"at": r.isoformat(), "command": "", "from_checkpoint": ""} for r in resumed]}
        (folder / "run.json").write_text(json.dumps(record))
    return folder


def test_the_most_recent_fit_is_the_one_launched_last_not_the_newest_file(tmp_path):
    now = datetime.now(UTC).timestamp()
    early = run(tmp_path, "version_0", "last.ckpt", started=T0, mtime=now + 3600)  # its file is the newest
    late = run(tmp_path, "version_1", "last.ckpt", started=T0 + timedelta(hours=1), mtime=now)
    assert most_recent_fit([early, late]) == late
    assert why_most_recent(late) == "most recent fit: started 2026-12-15 19:02:03 UTC"
    # Resumed after the other's start: launched last.
    resumed = run(tmp_path, "version_2", "last.ckpt", started=T0 - timedelta(days=1),
                  resumed=(T0 + timedelta(hours=2),), mtime=now - 3600)
    assert most_recent_fit([early, late, resumed]) == resumed
    assert why_most_recent(resumed) == "most recent fit: resumed 2026-12-15 20:02:03 UTC"
    # A folder from before run records ranks below every recorded fit, whatever its files' times.
    legacy = run(tmp_path, "version_3", "last.ckpt", mtime=now + 7200)
    assert most_recent_fit([early, legacy]) == early
    assert why_most_recent(legacy).startswith("no run.json")
    # Only folders with a checkpoint count; ties go to the higher version.
    empty = run(tmp_path, "version_4", started=T0 + timedelta(days=1))
    twin = run(tmp_path, "version_5", "last.ckpt", started=T0 + timedelta(hours=1))
    assert most_recent_fit([empty, late, twin]) == twin
    assert most_recent_fit([empty]) is None


def test_a_resume_in_place_keeps_the_start_and_appends(tmp_path):
    folder = tmp_path / "version_0"
    first = record_fit_start(folder, ["fit", "--config", "quickstart"])
    assert first["resumed"] == [] and first["command"] == "python -m graphmatic_pl fit --config quickstart"
    last = folder / "checkpoints" / "last.ckpt"
    second = record_fit_start(folder, ["fit", "--ckpt_path", "last"], from_checkpoint=last)
    assert second["started"] == first["started"] and len(second["resumed"]) == 1
    assert second["resumed"][0]["from_checkpoint"] == str(last)
    assert datetime.fromisoformat(second["resumed"][0]["at"]) >= datetime.fromisoformat(first["started"])
    assert fit_record(folder) == second
    # A fit from another run's checkpoint, into the same folder, starts the record anew.
    other = record_fit_start(folder, ["fit"], from_checkpoint=tmp_path / "elsewhere" / "checkpoints" / "last.ckpt")
    assert other["resumed"] == [] and other["started"] != first["started"]
    assert is_fit_folder(folder) and not is_fit_folder(tmp_path)


def test_the_best_checkpoint_is_the_one_the_monitored_callback_names(tmp_path):
    folder = run(tmp_path, "version_0", "best-epoch=1.ckpt", "best-epoch=4.ckpt")
    os.utime(folder / "checkpoints" / "best-epoch=1.ckpt", (2e9, 2e9))  # the newer file is not the best
    # The unmonitored callback (writing last.ckpt) comes first, as Lightning may order them.
    torch.save({"callbacks": {UNMONITORED: {"best_model_path": str(folder / "checkpoints" / "last.ckpt")},
                              MONITORED: {"best_model_path": str(folder / "checkpoints" / "best-epoch=4.ckpt")}}},
               folder / "checkpoints" / "last.ckpt")
    assert best_checkpoint(folder).name == "best-epoch=4.ckpt"
    only_last = run(tmp_path, "version_1", "last.ckpt")
    assert best_checkpoint(only_last).name == "last.ckpt"
