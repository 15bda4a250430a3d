#!/usr/bin/env python3
"""Reads a pulvinus run into pandas and plots its fitness curve.

    python3 examples/analyse.py runs/first              # writes runs/first/fitness.png
    python3 examples/analyse.py runs/first --out f.png

It loads every evaluation of DIR/run.db (SQLite; its schema is in
docs/data.md) into a DataFrame with each one's genome and angular-movement
trace (unpacked from their compressed batches: genomes as JSON lines,
traces as little-endian f64, one value per control step), checks the traces
against the stored angular movement (the paper's measure is their sum),
and draws the best fitness so far, evaluation by evaluation, with each
round's population mean and best from the `rounds` table. It prints a
short summary. Needs pandas, numpy and matplotlib, and for stores since
schema version 3 zstd: Python 3.14's compression.zstd, or before 3.14
`pip install zstandard`.
"""

import argparse
import json
import sqlite3
import sys
import zlib
from pathlib import Path

try:  # Python 3.14 and later
    from compression.zstd import decompress as zstd_decompress
except ImportError:
    try:
        import zstandard

        zstd_decompress = zstandard.ZstdDecompressor().decompress
    except ImportError:
        zstd_decompress = None

import matplotlib

matplotlib.use("Agg")  # files only: no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def load(run_dir: Path):
    """The run's evaluations (with each one's genome and movement trace),
    its rounds and its configuration."""
    path = run_dir / "run.db"
    if not path.exists():
        sys.exit(f"error: {run_dir} holds no run (no run.db)")
    # Read-only: a run that is still going is not disturbed.
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        (version,) = db.execute("PRAGMA user_version").fetchone()
        columns = (
            "id, round, origin, accepted, status, fitness, light, energy, "
            "angular_movement, modules, servos, panels"
        )
        if version == 1:
            # Stores made before 2026-12-18 keep them in each row.
            evaluations = pd.read_sql(
                f"SELECT {columns}, movement_trace, genome FROM evaluations ORDER BY id", db
            )
            evaluations["movement"] = evaluations["movement_trace"].map(
                lambda blob: np.frombuffer(blob, dtype="<f8")
            )
            evaluations = evaluations.drop(columns="movement_trace")
        else:
            evaluations = pd.read_sql(
                f"SELECT {columns}, trace_steps FROM evaluations ORDER BY id", db
            )
            genomes, traces = unpack(db, evaluations["trace_steps"].to_numpy())
            evaluations["genome"] = genomes
            evaluations["movement"] = traces
        rounds = pd.read_sql(
            "SELECT round, evaluations, best_fitness, mean_fitness FROM rounds ORDER BY round",
            db,
        )
        (config,) = db.execute("SELECT value FROM meta WHERE key = 'config'").fetchone()
    finally:
        db.close()
    evaluations["genome"] = evaluations["genome"].map(json.loads)
    return evaluations, rounds, json.loads(config)


ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def decompress(blob):
    """A packed column: a zstd frame (schema version 3) or a zlib stream
    (version 2, and the batches a version-2 run had before it was
    continued), told apart by zstd's magic number."""
    if blob[:4] != ZSTD_MAGIC:
        return zlib.decompress(blob)
    if zstd_decompress is None:
        sys.exit("error: this run is packed with zstd: pip install zstandard (or use Python 3.14+)")
    return zstd_decompress(blob)


def unpack(db, trace_steps):
    """Every evaluation's genome (JSON text) and movement trace, in id order,
    from the packed batches of evaluation_data (docs/data.md): each holds
    `count` evaluations from `first`, its genomes compressed one JSON per
    line, its traces compressed little-endian f64, trace_steps each."""
    genomes, traces = [], []
    for first, count, packed_genomes, packed_traces in db.execute(
        "SELECT first, count, genomes, traces FROM evaluation_data ORDER BY first"
    ):
        assert first == len(genomes), "batches follow one another"
        genomes.extend(decompress(packed_genomes).decode().split("\n"))
        values = np.frombuffer(decompress(packed_traces), dtype="<f8")
        ends = np.cumsum(trace_steps[first : first + count])
        traces.extend(np.split(values, ends[:-1]))
    return genomes, traces


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run directory (master run --out DIR)")
    parser.add_argument("--out", type=Path, help="the plot (default: DIR/fitness.png)")
    args = parser.parse_args()
    evaluations, rounds, config = load(args.run)
    if evaluations.empty:
        sys.exit(f"error: {args.run} has no evaluations yet")

    # The trace is the movement step by step; the stored measure is its sum.
    scored = evaluations[evaluations["status"] == "ok"]
    sums = scored["movement"].map(np.sum)
    worst = float(np.max(np.abs(sums - scored["angular_movement"]))) if len(scored) else 0.0
    if worst > 1e-9:
        sys.exit(f"error: a movement trace does not sum to its angular movement ({worst:.3g} rad off)")

    evaluations["best_so_far"] = evaluations["fitness"].cummax()
    figure, axes = plt.subplots(figsize=(7, 4))
    axes.plot(evaluations["id"], evaluations["best_so_far"], label="best so far")
    axes.plot(rounds["evaluations"], rounds["mean_fitness"], label="population mean (per round)")
    axes.scatter(evaluations["id"], evaluations["fitness"], s=2, alpha=0.2, label="each evaluation")
    scenario = config["scenario"]
    axes.set_title(
        f"{args.run.name}: {scenario['environment']} light, up to {scenario['caps']['solar']} panels, "
        f"energy cost {scenario['energy_cost']}"
    )
    axes.set_xlabel("evaluation")
    axes.set_ylabel("fitness")
    axes.legend(loc="lower right")
    figure.tight_layout()
    out = args.out or args.run / "fitness.png"
    figure.savefig(out, dpi=120)

    best = evaluations.loc[evaluations["fitness"].idxmax()]
    steps = len(best["movement"])
    print(
        f"{len(evaluations)} evaluations in {len(rounds)} rounds; "
        f"{(evaluations['status'] == 'ok').mean():.0%} scored ok; "
        f"best fitness {best['fitness']:.4f} (evaluation {best['id']}, "
        f"{best['modules']} modules, {best['panels']} panels, "
        f"angular movement {best['angular_movement']:.3f} rad over {steps} steps); "
        f"plot in {out}"
    )


if __name__ == "__main__":
    main()
