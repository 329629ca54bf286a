"""The three readings of the paper's link-length rule, measured over many dataset seeds.

For every bundled family and every reading of ``length_rule.sampling`` (``rule``, ``clipped``,
``uniform``), the configurations of ``--seeds`` datasets (10 configurations and 10 validation
configurations each, as the paper) are planned exactly as ``generate`` plans them
(:func:`graphmatic_pl.data.generate.plan_configurations`; no samples are drawn), and this prints:

* ``at_bound``: per link, the share of the 10 configurations at a bound of the link's table range
  (``rule`` can also leave the range: ``outside``, the share outside it);
* ``mean_cm``: per link, the mean link length over the 10 configurations;
* ``spread_cm``: per link, the standard deviation of the link length over the 9 training
  configurations (how much the family varies), mean over seeds;
* ``margin_cm``: extrapolation chain minus the longest training chain (sum of U_i), median and minimum
  over seeds; ``links_out``: links of the extrapolation configuration outside the training min-max,
  mean over seeds, and ``out_1`` / ``out_2``: the share of seeds with at least one / two such links;
* ``val_diff_cm``: per link, the mean |U_val - U_nearest train| over the validation configurations
  (nearest training configuration in the Euclidean norm over links); ``val_links_1cm``: mean number of
  links on which a validation configuration differs by more than 1 cm from its nearest training one;
  ``val_inside``: share of validation configurations inside the training min-max on every link
  (1 by construction);
* ``val_over_train`` / ``val_over_extra``: share of the validation configurations whose chain is longer
  than every training chain / than the extrapolation chain (0 by construction), ``val_over_seeds``: share
  of seeds with a validation chain longer than every training chain; ``val_draws``: mean rule draws per
  accepted validation configuration. Each of these also under the first release's validation rule (every
  link inside the training min-max, no chain condition), with the suffix ``_first``; a seed has other
  validation configurations under the two rules exactly where the first has a chain longer than every
  training chain (``val_over_seeds_first``), and ``changed_seed0`` lists the ids that differ at seed 0.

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


def _planned(family, seed: int, chain_limit: bool) -> tuple[list, int]:
    """One dataset's plans, as ``generate`` plans them (``chain_limit=False``: the first release's
    validation rule), and the number of validation draws it took."""
    counting = _CountingFamily(family)
    spec = GenerationSpec(counting, samples_per_config=1, configs=10, validation_samples=10,
                          validation_configs=10, seed=seed)
    plans = plan_configurations(spec) if chain_limit else generate._plan(spec, chain_limit=False)
    return plans, counting.calls - spec.configs


def _validation_reach(plans: list, draws: int) -> dict:
    """Validation chains against the training and extrapolation chains of one planned dataset."""
    train = np.array([p.lengths for p in plans if p.role == "train"]).sum(axis=1)
    extra = np.array([p.lengths for p in plans if p.role == "extrapolation"]).sum()
    val = np.array([p.lengths for p in plans if p.role == "validation"]).sum(axis=1)
    return {"over_train": val > train.max(), "over_extra": val > extra, "draws": draws / len(val)}


def measure(family_name: str, sampling: str, seeds: int) -> dict:
    family = load_family(family_name).with_length_sampling(sampling)
    lo = np.array([j.length_range[0] for j in family.joints])
    hi = np.array([j.length_range[1] for j in family.joints])
    varying = hi > lo
    at_bound, outside, means, spread, margins, links_out = [], [], [], [], [], []
    val_diff, val_far, val_inside = [], [], []
    reach: dict[str, list[dict]] = {"": [], "_first": []}
    for seed in range(seeds):
        plans, draws = _planned(family, seed, chain_limit=True)
        first, first_draws = _planned(family, seed, chain_limit=False)
        assert first[:10] == plans[:10]  # the two rules differ in the validation configurations only
        reach[""].append(_validation_reach(plans, draws))
        reach["_first"].append(_validation_reach(first, first_draws))
        if seed == 0:
            changed = [a.config_id for a, b in zip(plans[10:], first[10:]) if a != b]
        main = np.array([p.lengths for p in plans if p.role != "validation"])
        train = np.array([p.lengths for p in plans if p.role == "train"])
        extra = np.array([p.lengths for p in plans if p.role == "extrapolation"])[0]
        val = np.array([p.lengths for p in plans if p.role == "validation"])
        at_bound.append((np.isclose(main, lo, rtol=0, atol=1e-12) | np.isclose(main, hi, rtol=0, atol=1e-12))
                        .mean(axis=0))
        outside.append(((main < lo - 1e-12) | (main > hi + 1e-12)).mean(axis=0))
        means.append(main.mean(axis=0))
        spread.append(train.std(axis=0))
        margins.append(extra.sum() - train.sum(axis=1).max())
        links_out.append(int(((extra > train.max(axis=0) + 1e-12) | (extra < train.min(axis=0) - 1e-12)).sum()))
        nearest = train[np.argmin(((val[:, None, :] - train[None]) ** 2).sum(-1), axis=1)]
        diff = np.abs(val - nearest)
        val_diff.append(diff.mean(axis=0))
        val_far.append((diff > 0.01).sum(axis=1).mean())
        val_inside.append(np.all((val >= train.min(0) - 1e-12) & (val <= train.max(0) + 1e-12), axis=1).mean())
    cm = 100.0
    links_out = np.array(links_out)
    row = {
        "family": family_name,
        "sampling": sampling,
        "seeds": seeds,
        "varying_links": varying.tolist(),
        "at_bound": np.mean(at_bound, axis=0).round(3).tolist(),
        "outside": np.mean(outside, axis=0).round(3).tolist(),
        "mean_cm": (cm * np.mean(means, axis=0)).round(1).tolist(),
        "spread_cm": (cm * np.mean(spread, axis=0)).round(2).tolist(),
        "margin_cm_median": round(cm * float(np.median(margins)), 2),
        "margin_cm_min": round(cm * float(np.min(margins)), 2),
        "links_out_mean": round(float(np.mean(links_out)), 2),
        "out_1": round(float(np.mean(links_out >= 1)), 3),
        "out_2": round(float(np.mean(links_out >= 2)), 3),
        "val_diff_cm": (cm * np.mean(val_diff, axis=0)).round(2).tolist(),
        "val_links_1cm": round(float(np.mean(val_far)), 2),
        "val_inside": round(float(np.mean(val_inside)), 3),
        "changed_seed0": changed,
    }
    for suffix, per_seed in reach.items():
        row[f"val_over_train{suffix}"] = round(float(np.mean([r["over_train"] for r in per_seed])), 4)
        row[f"val_over_extra{suffix}"] = round(float(np.mean([r["over_extra"] for r in per_seed])), 4)
        row[f"val_over_seeds{suffix}"] = round(float(np.mean([r["over_train"].any() for r in per_seed])), 3)
        row[f"val_draws{suffix}"] = round(float(np.mean([r["draws"] for r in per_seed])), 1)
    return row


def markdown(rows: list[dict]) -> str:
    def links(values, varying):
        return " / ".join(f"{v:g}" if var else "–" for v, var in zip(values, varying))

    def pct(share):
        return f"{100 * share:.1f} %"

    out = ["| family | sampling | at a table bound, per link | outside the table | mean (cm) "
           "| spread over training (cm) | validation vs nearest training (cm) | val links > 1 cm |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v = r["varying_links"]
        out.append(f"| {r['family']} | {r['sampling']} | {links(r['at_bound'], v)} | {links(r['outside'], v)} "
                   f"| {links(r['mean_cm'], v)} | {links(r['spread_cm'], v)} | {links(r['val_diff_cm'], v)} "
                   f"| {r['val_links_1cm']:g} |")
    out += ["", "| family | sampling | margin median (min) cm | extrapolation links outside training, mean "
            "| seeds with >= 1 | seeds with >= 2 | val chains longer than every training chain: now (first rule) "
            "| val chains longer than the extrapolation chain: now (first rule) "
            "| seeds with a val chain longer than every training chain: now (first rule) "
            "| val draws: now (first rule) | val configs changed at seed 0 |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['family']} | {r['sampling']} | {r['margin_cm_median']:g} ({r['margin_cm_min']:g}) "
                   f"| {r['links_out_mean']:g} | {pct(r['out_1'])} | {pct(r['out_2'])} "
                   f"| {pct(r['val_over_train'])} ({pct(r['val_over_train_first'])}) "
                   f"| {pct(r['val_over_extra'])} ({pct(r['val_over_extra_first'])}) "
                   f"| {pct(r['val_over_seeds'])} ({pct(r['val_over_seeds_first'])}) "
                   f"| {r['val_draws']:g} ({r['val_draws_first']:g}) "
                   f"| {', '.join(map(str, r['changed_seed0'])) or 'none'} |")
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
