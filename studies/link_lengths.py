"""The three readings of the paper's link-length rule, measured over many dataset seeds.

For every bundled family and every reading of ``length_rule.sampling`` (``rule``, ``clipped``,
``uniform``), the configurations of ``--seeds`` datasets (10 configurations and 10 validation
configurations each, as the paper) are planned exactly as ``generate`` plans them
(:func:`graphmatic_pl.data.generate.plan_configurations`; no samples are drawn), and this prints:

* ``at_bound``: per link, the share of the 10 configurations at a bound of the link's table range
  (``rule`` can also leave the range: ``outside``, the share outside it);
* ``spread_cm``: per link, the standard deviation of the link length over the 9 training
  configurations (how much the family varies), mean over seeds;
* ``margin_cm``: extrapolation chain minus the longest training chain (sum of U_i), median and minimum
  over seeds; ``links_out``: links of the extrapolation configuration outside the training min-max,
  mean over seeds, and ``any_out``: the share of seeds with at least one;
* ``val_diff_cm``: per link, the mean |U_val - U_nearest train| over the validation configurations
  (nearest training configuration in the Euclidean norm over links); ``val_links_1cm``: mean number of
  links on which a validation configuration differs by more than 1 cm from its nearest training one;
  ``val_inside``: share of validation configurations inside the training min-max on every link
  (1 by construction); ``val_draws``: mean rule draws per accepted validation configuration.

    python studies/link_lengths.py --seeds 200 --markdown
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from graphmatic_pl.data import generate
from graphmatic_pl.data.generate import GenerationSpec, plan_configurations
from graphmatic_pl.kinematics.family import LENGTH_SAMPLINGS, load_family


class _CountingFamily:
    """Counts validation draws: wraps ``sample_link_lengths`` of a family."""

    def __init__(self, family):
        self.family, self.calls = family, 0

    def __getattr__(self, name):
        return getattr(self.family, name)

    def sample_link_lengths(self, rng):
        self.calls += 1
        return self.family.sample_link_lengths(rng)


def measure(family_name: str, sampling: str, seeds: int) -> dict:
    family = load_family(family_name).with_length_sampling(sampling)
    lo = np.array([j.length_range[0] for j in family.joints])
    hi = np.array([j.length_range[1] for j in family.joints])
    varying = hi > lo
    at_bound, outside, spread, margins, links_out = [], [], [], [], []
    val_diff, val_far, val_inside, draws = [], [], [], []
    for seed in range(seeds):
        counting = _CountingFamily(family)
        spec = GenerationSpec(counting, samples_per_config=1, configs=10, validation_samples=10,
                              validation_configs=10, seed=seed)
        plans = plan_configurations(spec)
        main = np.array([p.lengths for p in plans if p.role != "validation"])
        train = np.array([p.lengths for p in plans if p.role == "train"])
        extra = np.array([p.lengths for p in plans if p.role == "extrapolation"])[0]
        val = np.array([p.lengths for p in plans if p.role == "validation"])
        draws.append((counting.calls - 10) / len(val))
        at_bound.append((np.isclose(main, lo, rtol=0, atol=1e-12) | np.isclose(main, hi, rtol=0, atol=1e-12))
                        .mean(axis=0))
        outside.append(((main < lo - 1e-12) | (main > hi + 1e-12)).mean(axis=0))
        spread.append(train.std(axis=0))
        margins.append(extra.sum() - train.sum(axis=1).max())
        links_out.append(int(((extra > train.max(axis=0) + 1e-12) | (extra < train.min(axis=0) - 1e-12)).sum()))
        nearest = train[np.argmin(((val[:, None, :] - train[None]) ** 2).sum(-1), axis=1)]
        diff = np.abs(val - nearest)
        val_diff.append(diff.mean(axis=0))
        val_far.append((diff > 0.01).sum(axis=1).mean())
        val_inside.append(np.all((val >= train.min(0) - 1e-12) & (val <= train.max(0) + 1e-12), axis=1).mean())
    cm = 100.0
    return {
        "family": family_name,
        "sampling": sampling,
        "seeds": seeds,
        "varying_links": varying.tolist(),
        "at_bound": np.mean(at_bound, axis=0).round(3).tolist(),
        "outside": np.mean(outside, axis=0).round(3).tolist(),
        "spread_cm": (cm * np.mean(spread, axis=0)).round(2).tolist(),
        "margin_cm_median": round(cm * float(np.median(margins)), 2),
        "margin_cm_min": round(cm * float(np.min(margins)), 2),
        "links_out_mean": round(float(np.mean(links_out)), 2),
        "any_out": round(float(np.mean(np.array(links_out) > 0)), 3),
        "val_diff_cm": (cm * np.mean(val_diff, axis=0)).round(2).tolist(),
        "val_links_1cm": round(float(np.mean(val_far)), 2),
        "val_inside": round(float(np.mean(val_inside)), 3),
        "val_draws": round(float(np.mean(draws)), 1),
    }


def markdown(rows: list[dict]) -> str:
    def links(values, varying):
        return " / ".join(f"{v:g}" if var else "–" for v, var in zip(values, varying))

    out = ["| family | sampling | at a table bound, per link | outside the table | spread over training (cm) "
           "| margin median (min) cm | extrapolation links outside training (seeds with one) "
           "| validation vs nearest training (cm) | val links > 1 cm | val draws |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v = r["varying_links"]
        out.append(f"| {r['family']} | {r['sampling']} | {links(r['at_bound'], v)} | {links(r['outside'], v)} "
                   f"| {links(r['spread_cm'], v)} | {r['margin_cm_median']:g} ({r['margin_cm_min']:g}) "
                   f"| {r['links_out_mean']:g} ({100 * r['any_out']:.0f} %) | {links(r['val_diff_cm'], v)} "
                   f"| {r['val_links_1cm']:g} | {r['val_draws']:g} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=200, help="dataset seeds per family and reading")
    parser.add_argument("--families", nargs="+", default=["dof3", "dof5", "dof6"])
    parser.add_argument("--markdown", action="store_true", help="print a markdown table instead of JSON lines")
    args = parser.parse_args(argv)
    assert generate._LINK_TRIES >= 1000
    rows = [measure(f, s, args.seeds) for f in args.families for s in LENGTH_SAMPLINGS]
    if args.markdown:
        print(markdown(rows))
    else:
        for row in rows:
            print(json.dumps(row))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
