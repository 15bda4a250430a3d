#!/usr/bin/env python3
"""How faithfully pulvinus simulates the robots evolution found: each run's
best robot against MuJoCo, and its parts against each other.

    python3 worker/tools/fidelity.py runs/fidelity/*/* [--master BIN] [--json OUT]

For each run directory (or best.json, or genome file) given, its best robot
is exported as MJCF with its control sequence (`master export-mjcf`),
replayed in MuJoCo at 0.1 ms (`mujoco_replay.py`), and MuJoCo's motion is
scored by pulvinus's scorer (`master evaluate --motion`). The episode is
also audited (`master evaluate --audit`): at every physics step, the
deepest interpenetration of two of the robot's parts, by a test neither
engine's collision detection uses. Prints a row per robot and the summary:
the per-servo RMS against MuJoCo over every servo of every robot (median,
p95, largest), the largest fitness difference, and the deepest overlap.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mujoco_replay import Replay, master_binary, read_controls, scores, tracking, write_motion  # noqa: E402


def genome_of(path):
    """A run directory's best.json, or the file itself."""
    best = os.path.join(path, "best.json")
    return best if os.path.isdir(path) else path if os.path.isfile(path) else sys.exit(f"{path}: neither a run directory nor a genome file")


def run(master, args):
    done = subprocess.run([master] + args, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"master {' '.join(args)} failed: {done.stderr.strip()}")
    return done.stdout


def robot(master, path, work):
    """One robot's figures."""
    genome = genome_of(path)
    xml, controls, motion = (os.path.join(work, name) for name in ("robot.xml", "controls.csv", "motion.csv"))
    run(master, ["export-mjcf", genome, "-o", xml, "--controls", controls])
    model = mujoco.MjModel.from_xml_path(xml)
    servos, times, targets, angles = read_controls(controls)
    replay = Replay(model, servos, float(np.median(np.diff(times))))
    report, measured = tracking(replay, targets, angles, servos)
    write_motion(motion, servos, times, targets, measured)
    ours, theirs = scores(master, genome, motion)
    audit = json.loads(run(master, ["evaluate", genome, "--audit"]))
    return {
        "robot": path,
        "servos": [s["rms_degrees"] for s in report["servos"] if s["servo"].startswith("servo_")],
        "petals": [s["rms_degrees"] for s in report["servos"] if not s["servo"].startswith("servo_")],
        "fitness": ours["fitness"],
        "mujoco_fitness": theirs["fitness"],
        "fitness_difference": (theirs["fitness"] - ours["fitness"]) / abs(ours["fitness"]) if ours["fitness"] else 0.0,
        "overlap_mm": audit["deepest_overlap"]["depth_mm"],
        "overlap_parts": audit["deepest_overlap"].get("parts", []),
        "mujoco_overlap_mm": report["overlap_in_mujoco_poses"]["self"]["deepest_mm"],
    }


def percentile(values, q):
    return float(np.percentile(values, q)) if values else 0.0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("robots", nargs="+", help="run directories, best.json files or genome files")
    parser.add_argument("--master", help="the master binary (default: target/release/master, else the PATH)")
    parser.add_argument("--json", help="also write every robot's figures to this file")
    args = parser.parse_args()
    master = master_binary(args.master)
    rows = []
    with tempfile.TemporaryDirectory(prefix="fidelity-") as work:
        for i, path in enumerate(args.robots):
            row = robot(master, path, work)
            rows.append(row)
            worst = max(row["servos"] + row["petals"], default=0.0)
            print(
                f"[{i + 1}/{len(args.robots)}] {path}: worst hinge RMS {worst:.2f}°, fitness {row['fitness']:.4f} "
                f"(MuJoCo's motion {row['mujoco_fitness']:.4f}, {100 * row['fitness_difference']:+.2f} %), "
                f"deepest overlap {row['overlap_mm']:.2f} mm",
                file=sys.stderr,
            )
    servos = [x for r in rows for x in r["servos"]]
    petals = [x for r in rows for x in r["petals"]]
    worst_fitness = max(rows, key=lambda r: abs(r["fitness_difference"]))
    deepest = max(rows, key=lambda r: r["overlap_mm"])
    print(f"| robots | servos | servo RMS median | p95 | largest | petal RMS largest | largest fitness difference | deepest overlap (every physics step) | deepest in MuJoCo's poses |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {len(rows)} | {len(servos)} | {percentile(servos, 50):.3f}° | {percentile(servos, 95):.3f}° | {max(servos, default=0):.3f}° "
        f"| {max(petals, default=0):.3f}° | {100 * abs(worst_fitness['fitness_difference']):.2f} % | {deepest['overlap_mm']:.2f} mm "
        f"| {max(r['mujoco_overlap_mm'] for r in rows):.2f} mm |"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
