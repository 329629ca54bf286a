"""Wall time and peak memory of the dataset generator, run as a subprocess per family.

Each family runs ``python -m graphmatic_pl generate ... --quiet`` in a fresh folder (a temporary
directory, removed afterwards unless ``--keep``), so the timing covers everything a user waits for:
interpreter start and imports, planning, sampling, distinctness filtering, forward kinematics of the
poses, parquet writing and the manifest.

Memory, three figures (MiB = 2^20 bytes):

* ``<family>_peak_rss_mb``: the largest *sum* of the resident set sizes of the generator process and
  all its descendants (pool workers, the multiprocessing manager), sampled with psutil every
  ``--poll-interval`` seconds. Pages shared between processes (the torch libraries, among others)
  are counted once per process, so this overstates the machine's memory use somewhat; a
  spike shorter than the poll interval can be missed.
* ``<family>_peak_pss_mb``: the summed proportional set size (shared pages split between the
  processes sharing them), sampled every fifth poll: the closest of the three to the memory the
  machine needs.
* ``<family>_max_process_rss_mb``: the kernel's high-water mark of the single largest process of the
  tree (``ru_maxrss`` of ``os.wait4`` on the generator, which folds in its reaped descendants: the
  same figure ``getrusage(RUSAGE_CHILDREN)`` accumulates). Exact, but with ``--workers > 1`` it is
  the largest one process, not the total.

Without psutil only the ``max_process`` figure is available and ``<family>_peak_rss_mb`` reports it
(``rss_method`` says which).

    python benchmarks/generate.py --json generate.json
    python benchmarks/generate.py --families dof6 --paper-scale --workers 2 --json gen6.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

try:
    from benchmarks import _common
except ImportError:  # run as a script: python benchmarks/<name>.py
    import _common
from pathlib import Path

try:
    import psutil
except ImportError:  # pragma: no cover - psutil is optional
    psutil = None

#: Samples per configuration of the paper's datasets.
PAPER_SAMPLES = {"dof3": 500_000, "dof5": 1_000_000, "dof6": 2_000_000}
MIB = float(1 << 20)


class _TreeSampler:
    """Samples the memory of a process and its descendants, cheaply enough not to slow them down.

    Listing descendants scans all of /proc, so the list is refreshed every ``refresh`` seconds only;
    the RSS (``/proc/<pid>/statm``) is read every poll, the PSS (``smaps_rollup``, dearer) every
    ``pss_every`` polls. Processes may vanish at any time; they are skipped.
    """

    def __init__(self, pid: int, refresh: float = 1.0, pss_every: int = 5) -> None:
        self.root = psutil.Process(pid)
        self.refresh, self.pss_every = refresh, pss_every
        self.procs: list = [self.root]
        self.listed = 0.0
        self.polls = 0
        self.peak_rss_sum = self.peak_rss_one = self.peak_pss_sum = 0

    def poll(self) -> None:
        now = time.monotonic()
        if now - self.listed >= self.refresh:
            try:
                self.procs = [self.root, *self.root.children(recursive=True)]
            except psutil.Error:
                return
            self.listed = now
        full = self.polls % self.pss_every == 0
        rss, pss = [], []
        for proc in self.procs:
            try:
                info = proc.memory_full_info() if full else proc.memory_info()
            except psutil.Error:
                continue
            rss.append(info.rss)
            pss.append(getattr(info, "pss", info.rss))
        self.polls += 1
        self.peak_rss_sum = max(self.peak_rss_sum, sum(rss))
        self.peak_rss_one = max(self.peak_rss_one, max(rss, default=0))
        if full:
            self.peak_pss_sum = max(self.peak_pss_sum, sum(pss))


def run_generator(args: list[str], poll: float, log_dir: Path) -> dict:
    """Run ``python -m graphmatic_pl generate *args``; its wall time, exit code and memory figures."""
    stdout, stderr = log_dir / "stdout.txt", log_dir / "stderr.txt"
    own_cpu = time.process_time()
    with open(stdout, "wb") as out, open(stderr, "wb") as err:
        start = time.perf_counter()
        command = [sys.executable, "-m", "graphmatic_pl", "generate", *args]
        proc = subprocess.Popen(command, stdout=out, stderr=err)
        sampler = _TreeSampler(proc.pid) if psutil is not None else None
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            if sampler is not None:
                try:
                    sampler.poll()
                except psutil.Error:
                    pass
            time.sleep(poll)
        seconds = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    sampled = sampler is not None
    return {
        "returncode": proc.returncode,
        "seconds": seconds,
        "cpu_seconds": usage.ru_utime + usage.ru_stime,
        "monitor_cpu_seconds": time.process_time() - own_cpu,
        "max_process_rss_mb": usage.ru_maxrss * 1024 / MIB,  # Linux reports kilobytes
        "sampled_tree_rss_mb": sampler.peak_rss_sum / MIB if sampled else None,
        "sampled_max_process_rss_mb": sampler.peak_rss_one / MIB if sampled else None,
        "sampled_tree_pss_mb": sampler.peak_pss_sum / MIB if sampled else None,
        "polls": sampler.polls if sampled else 0,
        "stdout": stdout.read_text().strip(),
        "stderr": stderr.read_text().strip(),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--families", nargs="+", default=["dof3", "dof5", "dof6"],
                        help="families to generate")
    parser.add_argument("--samples-per-config", type=int, default=100_000, help="accepted samples per config")
    paper = ", ".join(f"{k} {v}" for k, v in PAPER_SAMPLES.items())
    parser.add_argument("--paper-scale", action="store_true", help=f"the paper's samples per config: {paper}")
    parser.add_argument("--configs", type=int, default=10, help="configurations per family")
    parser.add_argument("--validation-samples", type=int, default=10_000,
                        help="validation samples per family")
    parser.add_argument("--workers", type=int, default=2, help="generator worker processes")
    parser.add_argument("--seed", type=int, default=0, help="generator seed")
    parser.add_argument("--root", type=Path, default=None,
                        help="folder below which a temporary data root is made (default: system temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep the generated data instead of removing it")
    parser.add_argument("--poll-interval", type=float, default=0.2, help="seconds between memory samples")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.paper_scale:
        unknown = [f for f in args.families if f not in PAPER_SAMPLES]
        if unknown:
            parser.error(f"--paper-scale: no paper size for {', '.join(unknown)}")

    if args.root is not None:
        args.root.mkdir(parents=True, exist_ok=True)
    data_root = Path(tempfile.mkdtemp(prefix="graphmatic-gen-bench-", dir=args.root))
    result: dict = {
        "families": args.families,
        "paper_scale": args.paper_scale,
        "configs": args.configs,
        "validation_samples": args.validation_samples,
        "workers": args.workers,
        "seed": args.seed,
        "rss_method": "psutil tree sum" if psutil is not None else "wait4 ru_maxrss (largest single process)",
        "rss_unit": "MiB (2^20 bytes)",
        "cpu_count": os.cpu_count(),
        "cpu_model": _common.cpu_model(),
        "processor": platform.processor(),
        "python": platform.python_version(),
    }
    try:
        import torch

        result["torch_version"] = torch.__version__
    except ImportError:  # pragma: no cover
        pass
    try:
        for family in args.families:
            samples = PAPER_SAMPLES[family] if args.paper_scale else args.samples_per_config
            root = data_root / family
            log_dir = data_root / f"{family}-logs"
            log_dir.mkdir()
            cli = ["--family", family, "--root", str(root), "--samples-per-config", str(samples),
                   "--configs", str(args.configs), "--validation-samples", str(args.validation_samples),
                   "--workers", str(args.workers), "--seed", str(args.seed), "--quiet"]
            run = run_generator(cli, args.poll_interval, log_dir)
            if run["returncode"] != 0:
                sys.stderr.write(run["stderr"] + "\n")
                raise SystemExit(f"{family}: the generator exited with code {run['returncode']}")
            folder = Path(run["stdout"].splitlines()[-1])
            manifest = json.loads((folder / "manifest.json").read_text())
            counts = manifest["counts"]
            accepted = counts["accepted"]
            disk = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
            peak = run["sampled_tree_rss_mb"] if psutil is not None else run["max_process_rss_mb"]
            result.update({
                f"{family}_accepted_per_s": accepted / run["seconds"],
                f"{family}_peak_rss_mb": peak,
                f"{family}_max_process_rss_mb": run["max_process_rss_mb"],
                f"{family}_peak_pss_mb": run["sampled_tree_pss_mb"],
                f"{family}_seconds": run["seconds"],
                f"{family}_samples_per_config": samples,
                f"{family}_accepted": accepted,
                f"{family}_candidates": sum(counts.values()),
                f"{family}_rejected": {k: v for k, v in counts.items() if k != "accepted"},
                f"{family}_disk_mb": disk / MIB,
                f"{family}_rss_polls": run["polls"],
                f"{family}_cpu_seconds": run["cpu_seconds"],
                f"{family}_monitor_cpu_seconds": run["monitor_cpu_seconds"],
            })
            print(f"{family}: {accepted:,} accepted of {sum(counts.values()):,} candidates in "
                  f"{run['seconds']:.1f} s ({accepted / run['seconds']:,.0f}/s), peak RSS {peak:,.0f} MiB "
                  f"(PSS {run['sampled_tree_pss_mb'] or 0:,.0f} MiB, "
                  f"largest process {run['max_process_rss_mb']:,.0f} MiB), {args.workers} workers",
                  flush=True)
            if not args.keep:
                shutil.rmtree(root, ignore_errors=True)
    finally:
        if args.keep:
            print(f"data kept in {data_root}")
        else:
            shutil.rmtree(data_root, ignore_errors=True)
    _common.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
