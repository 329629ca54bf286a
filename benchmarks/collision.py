"""Throughput of the two collision backends (python-fcl vs. batched torch) on the same candidates.

Beside the two rates, the vectorized backend's share of the machine's measured peak for its kind of work: its
arithmetic per candidate (``flops_per_candidate``, counted by hand from the code) times its rate, over the same run's
rate of float64 fused multiply-adds on tensors of the check's width (``elementwise_peak``).

The candidates are the generator's own: blocks of the candidate stream (``generate._candidates``) of
the first configuration that ``plan_configurations`` draws for the family, checked block by block as
the generator does. fcl checks every candidate once; the vectorized backend checks the same candidate
set ``--repeats`` times (it is ~100x faster, so one pass is too short to time reliably) and its
throughput is the candidates of one pass divided by the median time of a pass.

Both run on one thread by default (``--threads 1``): fcl is single-threaded and the generator's pool
workers set one torch thread each. With two torch threads on a two-core machine that is busy with
anything else, torch's OpenMP barriers make the vectorized backend one to two orders of magnitude
slower; ``--threads 2`` shows it.

    python benchmarks/collision.py --family dof6 --samples 20000 --json collision.json

A family with the robot's own shapes (``family from-urdf`` of a URDF with ``<collision>`` elements) is also checked
by python-fcl on the shapes themselves (``FclChecker(exact=True)``): ``exact_per_s``, and how the capsules' verdicts
compare with the shapes' (``missed``: in collision by the shapes, free by the capsules, which must be 0; ``extra``:
the other way round, the capsules' price).

    python -m graphmatic_pl family from-urdf examples/ur5e/urdf/ur5e.urdf --base base --tip tool0 -o ur5e.yaml
    python benchmarks/collision.py --family ur5e.yaml --samples 20000 --json collision-ur5e.json
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from graphmatic_pl.data.collision import FREE, FclChecker, LinkGeometry, make_checker
from graphmatic_pl.data.generate import BLOCK, GenerationSpec, _candidates, plan_configurations
from graphmatic_pl.kinematics.family import load_family

try:
    from benchmarks import _common
except ImportError:  # run as a script: python benchmarks/<name>.py
    import _common


def _blocks(spec: GenerationSpec, config_id: int, samples: int) -> list[np.ndarray]:
    """The first ``samples`` candidates of a configuration's stream, as the generator's blocks."""
    blocks = [_candidates(spec, config_id, b) for b in range(math.ceil(samples / BLOCK))]
    theta = np.concatenate(blocks)[:samples]
    return [theta[i:i + BLOCK] for i in range(0, samples, BLOCK)]


def _time_pass(checker, blocks: list[np.ndarray]) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    out = [checker.check(block) for block in blocks]
    return time.perf_counter() - start, np.concatenate(out)


def flops_per_candidate(geometry: LinkGeometry) -> int:
    """The float64 arithmetic of one candidate's vectorized check, counted by hand from the code: the D-H frames
    (``dh_frame_components``: 45 multiply-adds of the rotation, 12 of the origin, cos and sin counted as 1 each: 120
    per joint), each segment end (R p + o: up to 18 per end of a shape, 6 for a D-H end), each ground check (the
    plane: 6 per end) and each pair (``segment_distance_sq_components``: 9 differences, 5 dot products of 5, the
    denominator, the parameters and their clamps, the gap: 70)."""
    ends = 2 * len(geometry.segments) * (18 if geometry.shapes else 6)
    return 120 * geometry.table.dof + ends + 12 * len(geometry.ground) + 70 * len(geometry.pairs)


def elementwise_peak(width: int, repeats: int = 200) -> float:
    """The machine's float64 rate, flop/s, for the work the vectorized check is made of: fused multiply-adds
    (``torch.addcmul``) on tensors of the check's width (one value per candidate), in this process's threads."""
    a, b, c = (torch.rand(width, dtype=torch.float64) for _ in range(3))
    for _ in range(10):
        torch.addcmul(c, a, b)
    started = time.perf_counter()
    for _ in range(repeats):
        torch.addcmul(c, a, b)
    return 2.0 * width * repeats / (time.perf_counter() - started)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--family", default="dof6", help="bundled family name or family YAML path")
    parser.add_argument("--samples", type=int, default=20_000, help="candidates checked by both backends")
    parser.add_argument("--repeats", type=int, default=20, help="passes of the vectorized backend")
    parser.add_argument("--seed", type=int, default=0, help="generator seed the candidates come from")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads; 1 is how the generator's workers run (0: torch's default)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.samples < 1 or args.repeats < 1:
        parser.error("--samples and --repeats must be >= 1")
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    family = load_family(args.family)
    spec = GenerationSpec(family=family, samples_per_config=1, validation_samples=0, seed=args.seed)
    plan = plan_configurations(spec)[0]
    geometry = LinkGeometry.for_family(family, family.dh_table(np.array(plan.lengths)))
    blocks = _blocks(spec, plan.config_id, args.samples)

    vectorized = make_checker(geometry, "vectorized")
    fcl = make_checker(geometry, "fcl")
    _time_pass(vectorized, blocks[:1])  # warm-up: first torch calls allocate and pick kernels
    fcl.check(blocks[0][:100])

    fcl_seconds, fcl_out = _time_pass(fcl, blocks)
    vec_times, vec_out = [], None
    for _ in range(args.repeats):
        seconds, out = _time_pass(vectorized, blocks)
        vec_times.append(seconds)
        if vec_out is None:
            vec_out = out
        elif not np.array_equal(out, vec_out):
            raise RuntimeError("the vectorized backend is not deterministic")
    vec_seconds = statistics.median(vec_times)

    fcl_per_s = args.samples / fcl_seconds
    vectorized_per_s = args.samples / vec_seconds
    peak = elementwise_peak(BLOCK)
    flops = flops_per_candidate(geometry)
    counts = np.bincount(fcl_out, minlength=3)
    result = {
        "fcl_per_s": fcl_per_s,
        "vectorized_per_s": vectorized_per_s,
        "ratio": vectorized_per_s / fcl_per_s,
        "agreement": float(np.mean(fcl_out == vec_out)),
        "flops_per_candidate": flops,
        "elementwise_peak_gflops": peak / 1e9,
        "share_of_peak": vectorized_per_s * flops / peak,
        "family": family.name,
        "samples": args.samples,
        "config_id": plan.config_id,
        "link_lengths_m": list(plan.lengths),
        "seed": args.seed,
        "block": BLOCK,
        "fcl_seconds": fcl_seconds,
        "vectorized_repeats": args.repeats,
        "vectorized_seconds_median": vec_seconds,
        "vectorized_seconds_min": min(vec_times),
        "vectorized_seconds_max": max(vec_times),
        "fcl_outcomes": {"free": int(counts[0]), "ground": int(counts[1]), "self": int(counts[2])},
        "torch_threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "cpu_count": os.cpu_count(),
        "processor": platform.processor(),
        "cpu_model": _common.cpu_model(),
        "python": platform.python_version(),
    }
    if geometry.shapes:
        exact = FclChecker(geometry, exact=True)
        exact.check(blocks[0][:100])
        exact_seconds, exact_out = _time_pass(exact, blocks)
        result.update(exact_per_s=args.samples / exact_seconds, exact_seconds=exact_seconds,
                      missed=int(((exact_out != FREE) & (vec_out == FREE)).sum()),
                      extra=int(((exact_out == FREE) & (vec_out != FREE)).sum()),
                      exact_outcomes=dict(zip(("free", "ground", "self"), map(int, np.bincount(exact_out,
                                                                                            minlength=3)))))
        print(f"{family.name}: fcl on the shapes themselves {result['exact_per_s']:,.0f}/s; the capsules missed "
              f"{result['missed']} of their collisions and added {result['extra']:,}")
    print(f"{family.name}: fcl {fcl_per_s:,.0f}/s, vectorized {vectorized_per_s:,.0f}/s "
          f"(x{result['ratio']:.0f}), agreement {result['agreement']:.6f} on {args.samples:,} candidates, "
          f"{result['torch_threads']} torch threads; {flops:,} flop a candidate: {result['share_of_peak']:.1%} of "
          f"the same run's {peak / 1e9:.2f} GFLOP/s of float64 fused multiply-adds on {BLOCK:,}-wide tensors")
    _common.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
