#!/usr/bin/env python3
"""The tables of docs/findings.md, from `master report` output, checked with SciPy.

    master report runs/findings --out runs/findings-report
    master report runs/cost-sweep --out runs/cost-sweep-report
    master report runs/environments runs/findings/moving-solar5-cost0 \\
        --out runs/environments-report
    python3 examples/findings.py --findings runs/findings-report \\
        --sweep runs/cost-sweep-report --environments runs/environments-report

Each option is optional; the script prints, as Markdown, the tables it has
the data for:

- the paper's Mann-Whitney tests (`mann_whitney.csv`), each recomputed
  here with `scipy.stats.mannwhitneyu` from the per-run movements in
  `final.csv` and Holm's adjustment recomputed over the same family; the
  script exits with an error if SciPy disagrees with the report;
- the final best robots of the findings grid (from each run's best.json):
  panels and servos used, the share of panels that can turn, and the
  movement per turning panel;
- the cost sweep: per panel cap and energy cost, the median angular
  movement of the final best robots, how many moved at all, and SciPy's
  test of movement at that cost against cost 0;
- the environments: the mean over seeds of the best fitness so far at a
  few evaluation counts up to 9 200 (from `curves.csv`), the share of that
  best reached after the first 10 %, and the seeds that never beat their
  first round.

Needs pandas and scipy.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import pandas as pd
from scipy.stats import mannwhitneyu

# Movement (rad, summed over the episode) below which a robot counts as
# still: a servo at rest in contact jitters by far less than this.
STILL = 0.01


def holm(ps):
    """Holm's step-down adjustment, written from the definition."""
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    out = [0.0] * len(ps)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
        out[i] = running
    return out


def close(a, b, rel=1e-9):
    return math.isclose(a, b, rel_tol=rel, abs_tol=1e-300)


def sample(final, env, cap, cost, column="angular_movement"):
    rows = final[
        (final.environment == env)
        & (final.max_solar == cap)
        & (final.energy_cost == cost)
        & final.complete
    ]
    return rows[column].to_numpy()


def condition_of(label):
    """(cap a, cost a, cap b, cost b) of a comparison's label in the report."""
    # "cost 0 vs cost 8, ≤1 panel(s)" or "≤1 vs ≤5 panels, cost 0"
    if label.startswith("cost "):
        costs, cap = label.split(", ≤")
        a, b = costs.replace("cost ", "").split(" vs ")
        k = int(cap.split(" ")[0])
        return k, float(a), k, float(b)
    caps, cost = label.split(" panels, cost ")
    a, b = caps.replace("≤", "").split(" vs ")
    return int(a), float(cost), int(b), float(cost)


def paper_tests(report):
    final = pd.read_csv(report / "final.csv")
    tests = pd.read_csv(report / "mann_whitney.csv")
    tests = tests[tests.measure == "angular movement"].reset_index(drop=True)
    scipy_p = []
    for _, t in tests.iterrows():
        ka, ca, kb, cb = condition_of(t.comparison)
        a = sample(final, "moving", ka, ca)
        b = sample(final, "moving", kb, cb)
        r = mannwhitneyu(a, b, alternative="two-sided", method="auto")
        if not (close(r.statistic, t.u) and close(r.pvalue, t.p)):
            sys.exit(
                f"SciPy disagrees on {t.comparison}: U {r.statistic} p {r.pvalue}, "
                f"the report U {t.u} p {t.p}"
            )
        scipy_p.append(r.pvalue)
    all_tests = pd.read_csv(report / "mann_whitney.csv")
    if len(all_tests) == len(tests):
        for ours, theirs in zip(tests.p_holm, holm(scipy_p)):
            if not close(ours, theirs):
                sys.exit(f"Holm's adjustment disagrees: {ours} against {theirs}")
    print(
        "| comparison | n | medians (rad) | U | p | Holm p | direction | paper: direction, p | Holm p < 0.01 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for _, t in tests.iterrows():
        paper = (
            f"{t.paper_direction}, {t.paper_p:.2g}"
            if isinstance(t.paper_direction, str)
            else "(not tested)"
        )
        print(
            f"| {t.comparison} | {t.n_a} + {t.n_b} | {t.median_a:.3g} · {t.median_b:.3g} "
            f"| {t.u:g} | {t.p:.2g} | {t.p_holm:.2g} | {t.direction} | {paper} "
            f"| {'yes' if t.p_holm < 0.01 else 'no'} |"
        )
    print(
        f"\nEvery U and p above recomputed with scipy.stats.mannwhitneyu "
        f"(method auto, two-sided) from final.csv: {len(tests)} of {len(tests)} agree."
    )


def robots(report):
    """What the final best robots are made of, per condition, from each
    run's best.json (final.csv's `dir`): the panels and servos used, the
    share of panels behind at least one servo (a panel on the base's rigid
    part cannot turn, and the movement measure averages over panels), and
    the movement per panel that can turn."""
    final = pd.read_csv(report / "final.csv")
    final = final[(final.environment == "moving") & final.complete]
    rows = []
    for _, r in final.iterrows():
        plan = json.loads((Path(r.dir) / "best.json").read_text())["body_plan"]
        roots = {s["id"] for s in plan["segments"] if s["joint"] is None}
        panels = len(plan["panels"])
        turning = sum(1 for p in plan["panels"] if p["segment"] not in roots)
        rows.append(
            dict(
                max_solar=r.max_solar,
                energy_cost=r.energy_cost,
                panels=panels,
                servos=len(plan["joints"]),
                turning=turning,
                movement=r.angular_movement,
                per_turning=r.angular_movement * panels / turning if turning else 0.0,
            )
        )
    robots = pd.DataFrame(rows)
    print(
        "| condition | runs | panels (median) | servos (median) | panels that can turn | "
        "median movement (rad) | median movement of a panel that can turn (rad) |"
    )
    print("|---|---|---|---|---|---|---|")
    for (cost, cap), g in robots.groupby(["energy_cost", "max_solar"]):
        print(
            f"| ≤{cap} panels, cost {cost:g} | {len(g)} | {g.panels.median():g} | "
            f"{g.servos.median():g} | {g.turning.sum()} of {g.panels.sum()} "
            f"({g.turning.sum() / g.panels.sum():.0%}) | {g.movement.median():.3g} | "
            f"{g.per_turning.median():.3g} |"
        )


def sweep(report):
    final = pd.read_csv(report / "final.csv")
    final = final[(final.environment == "moving") & final.complete]
    costs = sorted(final.energy_cost.unique())
    caps = sorted(final.max_solar.unique())
    print(
        "| energy cost c | "
        + " | ".join(f"≤{k}: median movement, moving, p vs c = 0" for k in caps)
        + " |"
    )
    print("|---|" + "---|" * len(caps))
    for c in costs:
        cells = []
        for k in caps:
            m = sample(final, "moving", k, c)
            zero = sample(final, "moving", k, 0.0)
            moving = int((m > STILL).sum())
            if c == 0.0:
                p = "–"
            else:
                p = f"{mannwhitneyu(zero, m, alternative='two-sided').pvalue:.2g}"
            cells.append(f"{pd.Series(m).median():.3g} rad, {moving}/{len(m)}, {p}")
        print(f"| {c:g} | " + " | ".join(cells) + " |")
    print(
        f"\nMovement: the final best robot's angular movement (the paper's measure, rad); "
        f"moving: runs whose best robot's panels turned more than {STILL} rad; "
        "p: scipy.stats.mannwhitneyu, two-sided, against cost 0 at the same cap."
    )
    print("\n| energy cost c | " + " | ".join(f"≤{k}: median best fitness" for k in caps) + " |")
    print("|---|" + "---|" * len(caps))
    for c in costs:
        cells = [
            f"{pd.Series(sample(final, 'moving', k, c, 'best_fitness')).median():.3f}"
            for k in caps
        ]
        print(f"| {c:g} | " + " | ".join(cells) + " |")


def environments(report, budget=9200):
    """Per environment at cost 0: the mean over seeds of the best fitness so
    far at a few evaluation counts up to `budget` (runs with a larger budget
    are read up to it), the share of that best reached after the first 10 %,
    and how many seeds never improved on their first round."""
    at = [budget // 10, budget // 4, budget // 2, budget]
    curves = pd.read_csv(report / "curves.csv")
    curves = curves[(curves.energy_cost == 0.0) & (curves.evaluations <= budget)]
    for k in sorted(curves.max_solar.unique()):
        c = curves[curves.max_solar == k]
        envs = [
            e
            for e in ["stationary", "constrained", "blocked", "moving"]
            if e in set(c.environment)
        ]
        if len(envs) < 2:
            continue
        print(
            f"| environment (≤{k} panels, cost 0) | seeds | "
            + " | ".join(f"mean best at {n}" for n in at)
            + f" | share of the best at {budget} reached by {at[0]} | seeds stuck at their first round's best |"
        )
        print("|---|---|" + "---|" * len(at) + "---|---|")
        for env in envs:
            runs = c[c.environment == env]
            seeds = sorted(runs.seed.unique())
            means = []
            for n in at:
                values = [
                    runs[(runs.seed == s) & (runs.evaluations <= n)].best_fitness.max()
                    for s in seeds
                ]
                means.append(sum(values) / len(values))
            shares, stuck = [], 0
            for s in seeds:
                r = runs[runs.seed == s]
                end = r.best_fitness.max()
                early = r[r.evaluations <= at[0]].best_fitness.max()
                first = r[r.evaluations <= 92].best_fitness.max()
                shares.append(early / end if end > 0 else 1.0)
                stuck += int(first == end)
            print(
                f"| {env} | {len(seeds)} | "
                + " | ".join(f"{v:.3f}" for v in means)
                + f" | {sum(shares) / len(shares):.1%} | {stuck} |"
            )
        print()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--findings", type=Path, help="report of findings.toml's grid")
    parser.add_argument("--sweep", type=Path, help="report of cost-sweep.toml's grid")
    parser.add_argument(
        "--environments", type=Path, help="report of environments.toml's grid with findings.toml's"
    )
    args = parser.parse_args()
    if not (args.findings or args.sweep or args.environments):
        parser.error("give at least one report directory")
    if args.findings:
        print("## The paper's tests\n")
        paper_tests(args.findings)
        print("\n## The final best robots\n")
        robots(args.findings)
        print()
    if args.sweep:
        print("## The cost sweep\n")
        sweep(args.sweep)
        print()
    if args.environments:
        print("## The environments\n")
        environments(args.environments)


if __name__ == "__main__":
    main()
