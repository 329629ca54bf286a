"""The dataset generator: collision-free, 1-degree-distinct samples of a family's configurations.

Layout of a generated dataset (see ``docs/data.md``)::

    <root>/<family>_n<samples>_c<configs>_val<validation>_s<seed>_<digest>/
        config_00.parquet ... config_09.parquet   one file per configuration
        validation.parquet                         all validation configurations
        manifest.json                              written last: the dataset is complete

Determinism: candidates come in fixed blocks of :data:`BLOCK` joint-angle vectors, each drawn from its
own ``SeedSequence(seed, spawn_key=(1, config_id, block))``; the distinctness rule is applied to that
stream in order, so the files depend on the arguments only, never on ``workers`` or on where an
earlier run was interrupted. Every configuration's file and a small sidecar with its counts are
written atomically; a rerun skips the configurations whose files check out.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import multiprocessing as mp
import os
import queue as queue_module
import shutil
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graphmatic_pl import __version__
from graphmatic_pl.data.collision import BACKENDS, FREE, GROUND, SELF, LinkGeometry, make_checker
from graphmatic_pl.data.distinct import DistinctFilter, joint_space_capacity
from graphmatic_pl.data.features import link_lengths
from graphmatic_pl.data.storage import (
    MANIFEST,
    read_manifest,
    samples_batch,
    sha256_file,
    write_json,
    write_parquet,
)
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import DH_FIELDS, Family
from graphmatic_pl.kinematics.pose import pose_from_matrix

__all__ = ["GenerationSpec", "ConfigPlan", "plan_configurations", "sample_configuration", "generate_dataset"]

#: Candidates per random block: the unit of the random stream (changing it changes the data).
BLOCK = 16_384
#: Version of the sampling procedure and file layout; part of every dataset's folder digest.
FORMAT_VERSION = 1
DUPLICATE = 3  # status code of a collision-free candidate rejected by the distinctness rule
_MAX_CHUNK_BLOCKS = 128
_STALL_CANDIDATES = 2_000_000  # window of the stall rule
_STALL_RATE = 1e-4  # fewer accepted per candidate than this over a window: the space is full
_LINK_TRIES = 100_000  # link-length draws per validation configuration before giving up
#: Marks the datasets whose validation configurations the chain condition of
#: :func:`plan_configurations` changed (it came after FORMAT_VERSION 1). Hashed only where it changes
#: them: a dataset of the first release stays valid exactly where its validation set is still right.
_VALIDATION_RULE = "links_and_chain"
ReportFn = Callable[[str, int], None]


@dataclass(frozen=True)
class GenerationSpec:
    """Everything that determines a dataset's content."""

    family: Family
    samples_per_config: int
    configs: int = 10
    validation_samples: int = 10_000
    validation_configs: int = 10
    seed: int = 0
    collision: str = "vectorized"

    def validate(self) -> None:
        """Raise :class:`UserInputError` for a request that cannot be generated."""
        if self.samples_per_config < 1:
            raise UserInputError(f"samples per configuration {self.samples_per_config}: expected a count >= 1")
        if self.configs < 2:
            raise UserInputError(f"configurations {self.configs}: expected >= 2 (one extrapolation configuration "
                                 "and at least one training configuration)")
        if self.validation_samples < 0:
            raise UserInputError(f"validation samples {self.validation_samples}: expected a count >= 0")
        if self.validation_samples and self.validation_configs < 1:
            raise UserInputError(f"validation configurations {self.validation_configs}: expected >= 1")
        if self.seed < 0:
            raise UserInputError(f"seed {self.seed}: expected an integer >= 0")
        if self.collision not in BACKENDS:
            raise UserInputError(f"collision backend {self.collision!r}: expected one of {', '.join(BACKENDS)}")
        widths = distinct_degrees(self.family, np.array([[j.theta_range[1] - j.theta_range[0]
                                                          for j in self.family.joints]]))[0]
        capacity = joint_space_capacity(widths, [j.is_periodic for j in self.family.joints])
        largest = max(self.samples_per_config, math.ceil(self.validation_samples / max(self.validation_configs, 1)))
        if largest > capacity:
            raise UserInputError(
                f"{largest} samples per configuration: the joint space of family '{self.family.name}' cannot "
                f"hold more than {int(capacity)} samples more than 1 degree apart"
            )

    def content(self) -> dict[str, Any]:
        """What the folder digest hashes (and the manifest records).

        ``validation_rule`` appears only where the chain condition of :func:`plan_configurations` gives
        other validation configurations than the first release's rule did: those datasets get a new
        folder, the others keep theirs.
        """
        return {
            "format_version": FORMAT_VERSION,
            "block": BLOCK,
            "family": self.family.content(),
            "samples_per_config": self.samples_per_config,
            "configs": self.configs,
            "validation_samples": self.validation_samples,
            "validation_configs": self.validation_configs,
            "seed": self.seed,
            "collision": self.collision,
            **({"validation_rule": _VALIDATION_RULE} if _chain_limit_changes_validation(self) else {}),
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.content(), sort_keys=True).encode()).hexdigest()[:10]

    def folder_name(self) -> str:
        return (f"{self.family.name}_n{self.samples_per_config}_c{self.configs}_val{self.validation_samples}"
                f"_s{self.seed}_{self.digest()}")


@dataclass(frozen=True)
class ConfigPlan:
    """One configuration to sample: its id, role, link lengths (m) and sample count."""

    config_id: int
    role: str  # "train", "extrapolation" or "validation"
    lengths: tuple[float, ...]
    samples: int


@dataclass
class ConfigSamples:
    """The accepted samples of one configuration and how many candidates each rule rejected."""

    plan: ConfigPlan
    theta: np.ndarray  # (N, n), radians
    counts: dict[str, int] = field(default_factory=dict)


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def plan_configurations(spec: GenerationSpec) -> list[ConfigPlan]:
    """Draw the link lengths of all configurations and assign roles.

    The ``configs`` configurations get ids 0..configs-1 in draw order; the one with the longest total
    chain is the extrapolation configuration, the others train. Validation configurations (ids from
    ``configs`` on) are drawn by the same rule and kept only inside the reachable area of the training
    configurations (the paper's words): every link length within their min-max and the total chain (sum
    of U_i) no longer than the longest training chain. ``validation_samples`` are split evenly over them.

    Raises:
        UserInputError: no such validation configuration among :data:`_LINK_TRIES` draws.
    """
    return _plan(spec, chain_limit=True)


def _plan(spec: GenerationSpec, chain_limit: bool) -> list[ConfigPlan]:
    """:func:`plan_configurations`; ``chain_limit=False`` is the first release's validation rule (links
    only), kept to tell which datasets the chain condition changes (:func:`_chain_limit_changes_validation`)."""
    family = spec.family
    rng = _rng(spec.seed, 0)
    lengths = np.stack([family.sample_link_lengths(rng) for _ in range(spec.configs)])
    longest = int(np.argmax(lengths.sum(axis=1)))
    plans = [
        ConfigPlan(i, "extrapolation" if i == longest else "train", tuple(map(float, lengths[i])),
                   spec.samples_per_config)
        for i in range(spec.configs)
    ]
    if spec.validation_samples == 0:
        return plans
    train = np.delete(lengths, longest, axis=0)
    low, high = train.min(axis=0), train.max(axis=0)
    # Inside the min-max on every link, a chain can still be longer than every training chain (and than
    # the extrapolation chain): its pose would lie outside the training data's reach.
    reach = train.sum(axis=1).max() if chain_limit else math.inf
    base, extra = divmod(spec.validation_samples, spec.validation_configs)
    for k in range(spec.validation_configs):
        for _ in range(_LINK_TRIES):
            candidate = family.sample_link_lengths(rng)
            if np.all(candidate >= low) and np.all(candidate <= high) and candidate.sum() <= reach:
                break
        else:
            raise UserInputError(
                f"family '{family.name}': no validation configuration with every link length within the "
                f"training ranges and a chain no longer than the longest training chain after {_LINK_TRIES} "
                "draws; use more --configs"
            )
        samples = base + (1 if k < extra else 0)
        if samples:
            plans.append(ConfigPlan(spec.configs + k, "validation", tuple(map(float, candidate)), samples))
    return plans


@functools.lru_cache(maxsize=64)
def _chain_limit_changes_validation(spec: GenerationSpec) -> bool:
    """Whether ``spec``'s validation configurations differ from those of the first release's rule.

    Both rules read the same random stream and the chain condition only rejects more, so they agree
    exactly until the first validation draw that is inside the training min-max but longer than the
    longest training chain. An invalid request counts as unchanged (it makes no dataset), and so does
    one for which neither rule finds its validation configurations.
    """
    try:
        spec.validate()
    except UserInputError:
        return False
    if spec.validation_samples == 0:
        return False

    def validation(chain_limit: bool) -> list[ConfigPlan] | None:
        try:
            return [p for p in _plan(spec, chain_limit) if p.role == "validation"]
        except UserInputError:
            return None

    return validation(True) != validation(False)


def distinct_degrees(family, theta: np.ndarray) -> np.ndarray:
    """Joint values (B, n) in the units the 1-degree distinctness compares: degrees, and for a sliding joint the
    same share of its travel as a degree is of a turn (``q / travel * 360``: 1 unit is travel / 360)."""
    scale = np.array([360.0 / (j.theta_range[1] - j.theta_range[0]) if j.prismatic else 180.0 / math.pi
                      for j in family.joints])
    return np.asarray(theta, dtype=np.float64) * scale


def _candidates(spec: GenerationSpec, config_id: int, block: int) -> np.ndarray:
    """Block ``block`` of the candidate stream of a configuration: (BLOCK, n) angles in radians."""
    joints = spec.family.joints
    low = np.array([j.theta_range[0] for j in joints])
    width = np.array([j.theta_range[1] - j.theta_range[0] for j in joints])
    theta = low + _rng(spec.seed, 1, config_id, block).random((BLOCK, len(joints))) * width
    periodic = np.array([j.is_periodic for j in joints])
    # A full-turn joint is stored in [0, 2 pi), whatever its range's origin.
    wrapped = np.mod(theta, 2.0 * math.pi)
    wrapped = np.where(wrapped >= 2.0 * math.pi, 0.0, wrapped)
    return np.where(periodic, wrapped, theta)


def sample_configuration(spec: GenerationSpec, plan: ConfigPlan, report: ReportFn | None = None) -> ConfigSamples:
    """Sample one configuration: the first ``plan.samples`` accepted candidates of its stream.

    Args:
        spec: the dataset request.
        plan: the configuration.
        report: called as ``report(kind, count)`` with kind ``free``, ``ground``, ``self`` after each
            block and ``duplicate`` / ``unused`` (negative corrections of ``free``) after each chunk.
    """
    report = report or (lambda kind, count: None)
    family = spec.family
    table = family.dh_table(np.array(plan.lengths))
    checker = make_checker(LinkGeometry.for_family(family, table), spec.collision)
    joints = family.joints
    periodic = np.array([j.is_periodic for j in joints])
    ranges = np.array([j.theta_range for j in joints])  # (n, 2): lower, upper
    low_deg, width_deg = distinct_degrees(family, np.stack([ranges[:, 0], ranges[:, 1] - ranges[:, 0]]))
    low_deg = np.where(periodic, 0.0, low_deg)
    distinct = DistinctFilter(low_deg, width_deg, periodic)

    tally = np.zeros(4, dtype=np.int64)  # candidates by status, up to the last accepted sample
    kept: list[np.ndarray] = []
    accepted, block = 0, 0
    window_candidates = window_accepted = 0
    while accepted < plan.samples:
        if block == 0:
            n_blocks = 1
        else:
            rate = max(accepted / (block * BLOCK), 1e-4)
            n_blocks = min(math.ceil((plan.samples - accepted) / rate * 1.02 / BLOCK), _MAX_CHUNK_BLOCKS)
        chunk_status, chunk_free = [], []
        for b in range(block, block + n_blocks):
            theta = _candidates(spec, plan.config_id, b)
            status = checker.check(theta)
            chunk_status.append(status)
            chunk_free.append(theta[status == FREE])
            report("free", int((status == FREE).sum()))
            report("ground", int((status == GROUND).sum()))
            report("self", int((status == SELF).sum()))
        block += n_blocks
        status = np.concatenate(chunk_status)
        free = np.concatenate(chunk_free)
        keep = distinct.add(distinct_degrees(family, free))
        status[np.flatnonzero(status == FREE)[~keep]] = DUPLICATE
        report("duplicate", -int((~keep).sum()))
        new = int(keep.sum())
        if accepted + new >= plan.samples:
            # The stream ends at the last sample needed: count and keep nothing after it.
            need = plan.samples - accepted
            cutoff = int(np.flatnonzero(status == FREE)[need - 1]) + 1
            tally += np.bincount(status[:cutoff], minlength=4)
            kept.append(free[keep][:need])
            report("unused", -(new - need))
            break
        tally += np.bincount(status, minlength=4)
        kept.append(free[keep])
        accepted += new
        window_candidates += len(status)
        window_accepted += new
        if window_candidates >= _STALL_CANDIDATES:
            # Random sequential sampling jams well below the packing bound: stop when it has.
            if window_accepted < _STALL_RATE * window_candidates:
                raise UserInputError(
                    f"configuration {plan.config_id}: only {window_accepted} samples accepted among the last "
                    f"{window_candidates} candidates after {accepted} accepted; the joint space cannot hold "
                    f"{plan.samples} collision-free samples more than 1 degree apart: ask for fewer samples"
                )
            window_candidates = window_accepted = 0
    counts = {
        "accepted": int(tally[FREE]),
        "rejected_ground": int(tally[GROUND]),
        "rejected_self_collision": int(tally[SELF]),
        "rejected_duplicate": int(tally[DUPLICATE]),
    }
    return ConfigSamples(plan=plan, theta=np.concatenate(kept), counts=counts)


def _record_batches(family: Family, parts: list[ConfigSamples], rows: int = 1 << 18):
    """The samples of one or more configurations as Arrow record batches of at most ``rows`` rows."""
    for part in parts:
        table = family.dh_table(np.array(part.plan.lengths))
        for start in range(0, len(part.theta), rows):
            theta = part.theta[start:start + rows]
            pose = pose_from_matrix(dh_frames(torch.from_numpy(theta), table)[:, -1]).numpy()
            dh = {key: np.broadcast_to(getattr(table, key), theta.shape) for key in DH_FIELDS}
            yield samples_batch(np.full(len(theta), part.plan.config_id), theta, dh, pose, family.prismatic)


# --- running the tasks ------------------------------------------------------------------------------

_worker_queue: Any = None


def _init_worker(progress_queue: Any) -> None:
    global _worker_queue
    _worker_queue = progress_queue
    torch.set_num_threads(1)
    # Ctrl-C is the parent's to handle (it stops the pool); workers would each print a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _queue_report(kind: str, count: int) -> None:
    if _worker_queue is not None:
        _worker_queue.put((kind, count))


def _config_file(config_id: int) -> str:
    return f"config_{config_id:02d}.parquet"


def _run_config(spec: GenerationSpec, plan: ConfigPlan, folder: Path, report: ReportFn | None = None) -> dict:
    """Sample one training / extrapolation configuration and write its file and sidecar."""
    samples = sample_configuration(spec, plan, report or _queue_report)
    path = folder / _config_file(plan.config_id)
    write_parquet(_record_batches(spec.family, [samples]), path)
    sidecar = {"config_id": plan.config_id, "digest": spec.digest(), "counts": samples.counts,
               "file": path.name, "sha256": sha256_file(path)}
    write_json(sidecar, folder / f".{path.stem}.json")
    return sidecar


def _run_validation(spec: GenerationSpec, plan: ConfigPlan, report: ReportFn | None = None) -> ConfigSamples:
    return sample_configuration(spec, plan, report or _queue_report)


def _finished(folder: Path, name: str, digest: str) -> dict | None:
    """The sidecar of a file an earlier run completed, if the file is intact."""
    sidecar = folder / f".{Path(name).stem}.json"
    try:
        info = json.loads(sidecar.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    path = folder / info.get("file", "")
    if info.get("digest") != digest or not path.is_file() or sha256_file(path) != info.get("sha256"):
        return None
    return info


class _Progress:
    """Progress bar in accepted samples with rejection counts and the acceptance rate."""

    def __init__(self, total: int, enabled: bool, initial: int = 0) -> None:
        from tqdm.auto import tqdm

        self.counts = {"free": 0, "ground": 0, "self": 0, "duplicate": 0}
        self.bar = tqdm(total=total, initial=initial, unit="sample", disable=not enabled, dynamic_ncols=True,
                        smoothing=0.05)
        self.last = 0.0

    def __call__(self, kind: str, count: int) -> None:
        if kind in ("free", "duplicate", "unused"):
            self.bar.update(count)
        if kind == "duplicate":
            self.counts["duplicate"] -= count
        elif kind in self.counts:
            self.counts[kind] += count
        now = time.monotonic()
        if now - self.last > 0.5:
            self.last = now
            c = self.counts
            self.bar.set_postfix({"ground": c["ground"], "self": c["self"], "dup": c["duplicate"]}, refresh=False)

    def close(self) -> None:
        self.bar.close()


def _check_writable(root: Path) -> None:
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise UserInputError(f"--root '{root}' is not writable ({err.strerror or err})") from None


def generate_dataset(spec: GenerationSpec, root: str | Path, workers: int = 1, progress: bool = True) -> Path:
    """Generate (or finish, or find) the dataset of ``spec`` below ``root``.

    Args:
        spec: what to generate.
        root: the data root; the dataset goes into ``root / spec.folder_name()``.
        workers: processes sampling configurations in parallel (the files do not depend on it).
        progress: show a progress bar and print a summary.

    Returns:
        The dataset folder, complete with its ``manifest.json``.

    Raises:
        UserInputError: the request is impossible or the root is not writable; nothing is left behind
            for a request refused up front.
    """
    spec.validate()
    if workers < 1:
        raise UserInputError(f"--workers {workers}: expected >= 1")
    # Planned first: an impossible request fails once here, not after the folder name planned it twice.
    plans = plan_configurations(spec)
    root = Path(root)
    folder = root / spec.folder_name()
    if (folder / MANIFEST).is_file():
        try:
            read_manifest(folder, verify=True)
            if progress:
                print(f"dataset complete: {folder}")
            return folder
        except UserInputError:
            try:
                (folder / MANIFEST).unlink()  # a damaged dataset is rebuilt, keeping the intact files
            except OSError as err:
                raise UserInputError(f"dataset '{folder}' is damaged and cannot be repaired ({err})") from None
    created = not folder.exists()
    _check_writable(root)
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob(".*.tmp-*"):
        stale.unlink(missing_ok=True)
    try:
        return _generate(spec, plans, folder, workers, progress)
    except UserInputError:
        if created:
            shutil.rmtree(folder, ignore_errors=True)
        raise


def _generate(spec: GenerationSpec, plans: list[ConfigPlan], folder: Path, workers: int, progress: bool) -> Path:
    digest = spec.digest()
    main_plans = [p for p in plans if p.role != "validation"]
    val_plans = [p for p in plans if p.role == "validation"]
    done = {p.config_id: info for p in main_plans if (info := _finished(folder, _config_file(p.config_id), digest))}
    val_done = _finished(folder, "validation.parquet", digest) if val_plans else None
    todo = [p for p in main_plans if p.config_id not in done]
    val_todo = [] if val_done else val_plans
    total = sum(p.samples for p in plans)
    initial = total - sum(p.samples for p in todo + val_todo)
    bar = _Progress(total, progress, initial)
    start = time.monotonic()
    val_samples: dict[int, ConfigSamples] = {}
    try:
        if workers == 1:
            # One torch thread, as in the pool's workers: the vectors are short and a second thread
            # gains little on an idle machine but loses a lot when the other core is busy.
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                for plan in todo:
                    done[plan.config_id] = _run_config(spec, plan, folder, bar)
                for plan in val_todo:
                    val_samples[plan.config_id] = _run_validation(spec, plan, bar)
            finally:
                torch.set_num_threads(threads)
        else:
            _run_pool(spec, todo, val_todo, folder, workers, bar, done, val_samples)
    finally:
        bar.close()
    if val_todo:
        parts = [val_samples[p.config_id] for p in val_plans]
        path = folder / "validation.parquet"
        write_parquet(_record_batches(spec.family, parts), path)
        counts = {k: sum(part.counts[k] for part in parts) for k in parts[0].counts}
        per_config = {str(part.plan.config_id): part.counts for part in parts}
        val_done = {"digest": digest, "file": path.name, "sha256": sha256_file(path), "counts": counts,
                    "per_config": per_config}
        write_json(val_done, folder / ".validation.json")
    manifest = _manifest(spec, plans, done, val_done)
    write_json(manifest, folder / MANIFEST)
    if progress:
        _print_summary(folder, manifest, time.monotonic() - start)
    return folder


def _run_pool(spec, todo, val_todo, folder, workers, bar, done, val_samples) -> None:
    context = mp.get_context("spawn")  # fork after torch has started threads can deadlock
    # Largest tasks first, so the pool is not left waiting on one long configuration at the end.
    tasks = sorted([(p, _run_config, (spec, p, folder)) for p in todo] +
                   [(p, _run_validation, (spec, p)) for p in val_todo], key=lambda task: -task[0].samples)
    with context.Manager() as manager:
        progress_queue = manager.Queue()
        with context.Pool(workers, initializer=_init_worker, initargs=(progress_queue,)) as pool:
            pending = [(plan, pool.apply_async(fn, args)) for plan, fn, args in tasks]
            while pending:
                try:
                    while True:
                        bar(*progress_queue.get(timeout=0.1))
                except queue_module.Empty:
                    pass
                for plan, job in [item for item in pending if item[1].ready()]:
                    result = job.get()  # re-raises a worker's error here
                    if plan.role == "validation":
                        val_samples[plan.config_id] = result
                    else:
                        done[plan.config_id] = result
                    pending.remove((plan, job))
            while not progress_queue.empty():
                bar(*progress_queue.get())


def _manifest(spec: GenerationSpec, plans: list[ConfigPlan], done: dict, val_done: dict | None) -> dict:
    configurations, files = [], {}
    totals = {"accepted": 0, "rejected_ground": 0, "rejected_self_collision": 0, "rejected_duplicate": 0}
    for plan in plans:
        table = spec.family.dh_table(np.array(plan.lengths))
        if plan.role == "validation":
            counts, name = val_done["per_config"][str(plan.config_id)], "validation.parquet"
        else:
            counts, name = done[plan.config_id]["counts"], _config_file(plan.config_id)
        for key in totals:
            totals[key] += counts[key]
        configurations.append({
            "config_id": plan.config_id,
            "role": plan.role,
            # U_i as the graphs read them from a D-H table (features.link_lengths): for the paper's rows the drawn
            # lengths themselves, for a real robot's rows hypot(a_i, d_i) (which can differ from the draw in the
            # last bit)
            "link_lengths": link_lengths(torch.from_numpy(table.a), torch.from_numpy(table.d),
                                         spec.family).tolist(),
            "dh": {k: getattr(table, k).tolist() for k in DH_FIELDS},
            "samples": plan.samples,
            "file": name,
            "counts": counts,
        })
    for info in done.values():
        files[info["file"]] = info["sha256"]
    if val_done:
        files[val_done["file"]] = val_done["sha256"]
    content = spec.content()
    return {
        **{k: v for k, v in content.items() if k != "family"},
        "package_version": __version__,
        "family": spec.family.to_dict(),
        "link_radius": spec.family.link_radius,
        "digest": spec.digest(),
        "configurations": configurations,
        "counts": totals,
        "files": dict(sorted(files.items())),
    }


def _print_summary(folder: Path, manifest: dict, seconds: float) -> None:
    c = manifest["counts"]
    candidates = sum(c.values())
    print(f"dataset: {folder}")
    print(f"  accepted {c['accepted']:,} of {candidates:,} candidates in {seconds:.1f} s; rejected: ground "
          f"{c['rejected_ground']:,}, self-collision {c['rejected_self_collision']:,}, "
          f"duplicate {c['rejected_duplicate']:,}")
    for conf in manifest["configurations"]:
        if conf["role"] != "validation":
            lengths = ", ".join(f"{100 * u:.1f}" for u in conf["link_lengths"])
            print(f"  config {conf['config_id']:2d} {conf['role']:<13} U = [{lengths}] cm")
