"""Parquet storage of samples: the column schema, atomic writes, checksums and the manifest.

The schema is documented in ``docs/data.md``. Files only ever get their final name once complete:
everything is written to a hidden temporary file in the same folder and renamed.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from graphmatic_pl.errors import UserInputError

__all__ = [
    "POSE_COLUMNS",
    "JOINT_COLUMNS",
    "columns",
    "samples_batch",
    "write_atomic",
    "write_parquet",
    "write_json",
    "sha256_file",
    "read_manifest",
    "read_samples",
]

#: Per-joint columns, repeated for i = 1..n as ``theta_i``, ``theta_deg_i``, ... A sliding joint's ``theta_i`` is its
#: travel q_i, metres (its ``d_i`` the offset q_i is added to), and its ``theta_deg_i`` NaN: not an angle.
JOINT_COLUMNS = ("theta", "theta_deg", "a", "d", "alpha", "theta_off")
#: End-effector pose columns (metres, radians; quaternion w, x, y, z with w >= 0).
POSE_COLUMNS = ("x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz")
MANIFEST = "manifest.json"


def columns(dof: int) -> list[str]:
    """All column names of a sample file of a ``dof``-joint family, in file order."""
    joint = [f"{name}_{i}" for i in range(1, dof + 1) for name in JOINT_COLUMNS]
    return ["config_id", *joint, *POSE_COLUMNS]


def samples_batch(config_id: np.ndarray, theta: np.ndarray, dh: dict[str, np.ndarray],
                  pose: np.ndarray, slides: np.ndarray | None = None) -> pa.RecordBatch:
    """Build an Arrow record batch of samples.

    Args:
        config_id: (N,) configuration of every sample.
        theta: (N, n) joint angles, radians.
        dh: per-sample D-H parameters ``a``, ``d``, ``alpha``, ``theta_off``, each (N, n).
        pose: (N, 10) end-effector poses in :data:`POSE_COLUMNS` order.
        slides: (n,) bool, the sliding joints (their ``theta_deg`` NaN), or ``None`` (every joint revolute).
    """
    n = theta.shape[1]
    data: dict[str, Any] = {"config_id": pa.array(config_id.astype(np.int32))}
    degrees = np.degrees(theta) if slides is None else np.where(slides, np.nan, np.degrees(theta))
    per_joint = {"theta": theta, "theta_deg": degrees, **dh}
    for i in range(n):
        for name in JOINT_COLUMNS:
            data[f"{name}_{i + 1}"] = pa.array(np.ascontiguousarray(per_joint[name][:, i], dtype=np.float64))
    for k, name in enumerate(POSE_COLUMNS):
        data[name] = pa.array(np.ascontiguousarray(pose[:, k], dtype=np.float64))
    return pa.record_batch(data)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a hidden temporary file beside ``path``, then rename it to ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _constant_columns(names: list[str]) -> list[str]:
    """Columns constant within a configuration: dictionary-encoded, they cost almost nothing."""
    constant = ("a_", "d_", "alpha_", "theta_off_")
    return [n for n in names if n == "config_id" or n.startswith(constant)]


def write_parquet(batches: pa.Table | Iterable[pa.RecordBatch], path: Path) -> None:
    """Write a table, or record batches streamed one row group each, to ``path`` atomically.

    Same data, same bytes: no timestamps are stored. Streaming keeps the memory of a 2-million-row
    configuration to one row group at a time.
    """
    if isinstance(batches, pa.Table):
        batches = batches.to_batches()

    def write(tmp: Path) -> None:
        writer = None
        try:
            for batch in batches:
                if writer is None:
                    writer = pq.ParquetWriter(tmp, batch.schema, compression="zstd",
                                              use_dictionary=_constant_columns(batch.schema.names))
                writer.write_batch(batch)
        finally:
            if writer is not None:
                writer.close()

    write_atomic(path, write)


def write_json(obj: Any, path: Path) -> None:
    """Write ``obj`` as indented, key-sorted JSON to ``path`` atomically."""
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n"))


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(folder: Path, verify: bool = False) -> dict[str, Any]:
    """The manifest of a generated dataset folder.

    Args:
        folder: the dataset folder.
        verify: also check the sha256 of every file it lists.

    Raises:
        UserInputError: the manifest is missing or unreadable, or a file is missing or corrupted.
    """
    path = folder / MANIFEST
    if not path.is_file():
        raise UserInputError(f"dataset '{folder}' has no {MANIFEST}: expected a folder written by "
                             "'python -m graphmatic_pl generate'")
    try:
        manifest = json.loads(path.read_text())
        files = manifest["files"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise UserInputError(f"'{path}' is not a valid dataset manifest") from None
    if verify:
        for name, expected in files.items():
            file = folder / name
            if not file.is_file():
                raise UserInputError(f"dataset file '{file}' is missing (listed in {MANIFEST})")
            if sha256_file(file) != expected:
                raise UserInputError(f"dataset file '{file}' is corrupted: its sha256 differs from {MANIFEST}")
    return manifest


def read_samples(path: Path, columns: list[str] | None = None) -> pa.Table:
    """Read a sample file (all columns unless ``columns`` is given).

    Raises:
        UserInputError: the file is missing or is not a readable Parquet file.
    """
    if not path.is_file():
        raise UserInputError(f"sample file '{path}' does not exist")
    try:
        return pq.read_table(path, columns=columns)
    except (pa.ArrowInvalid, OSError) as err:
        raise UserInputError(f"sample file '{path}' is not a readable Parquet file ({err})") from None
