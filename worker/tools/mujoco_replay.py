#!/usr/bin/env python3
"""Replays a pulvinus episode in MuJoCo.

    master export-mjcf best.json -o robot.xml --controls controls.csv
    python3 worker/tools/mujoco_replay.py robot.xml controls.csv --view
    python3 worker/tools/mujoco_replay.py robot.xml controls.csv [--json]

robot.xml is the robot as `master export-mjcf` writes it: its actuators
are the servo model, and its <custom> numerics carry the servo's
stiffness, damping and top speed. controls.csv is the episode's control
sequence: per control step its time, each servo's target and the angle
pulvinus measured (rad). Each control step the servo setpoint slews toward
the step's target at the top speed, and every MuJoCo step the actuator is
fed ctrl = s + (d/k)·ṡ, exactly as in `mujoco_reference.py`.

--view plays the episode in MuJoCo's viewer in real time, over and over,
until the window is closed. Without it the episode runs headless and the
script reports, per servo, how closely MuJoCo's angles track the pulvinus
angles (RMS and largest difference, degrees); --json prints that as JSON.

It also reports how far the robot's parts interpenetrate, by MuJoCo's own
collision pass over the model's contact pairs (the simulator's
self-collision filter): in the poses pulvinus measured, and in MuJoCo's.

With --genome (the genome file or best.json the model was exported from),
MuJoCo's motion is scored by the same scorer as pulvinus's (`master
evaluate GENOME --motion`, the master binary from --master or the PATH)
and its light, energy and fitness are reported beside pulvinus's own.
--motion-out writes MuJoCo's motion as a control sequence.
"""

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time

import mujoco
import numpy as np

from mujoco_reference import servo_ctrl


def read_controls(path):
    """The servo names, the times, the targets and the pulvinus angles."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][:2] != ["step", "time"]:
        sys.exit(f"{path}: not a control sequence (its header must start with step,time)")
    header = rows[0]
    servos = [h[len("target_"):] for h in header if h.startswith("target_")]
    target_at = [header.index(f"target_{s}") for s in servos]
    angle_at = [header.index(f"angle_{s}") for s in servos]
    body = [r for r in rows[1:] if r]
    if len(body) < 2:
        sys.exit(f"{path}: fewer than two control steps")
    try:
        times = np.array([float(r[1]) for r in body])
        targets = np.array([[float(r[i]) for i in target_at] for r in body]).reshape(len(body), len(servos))
        angles = np.array([[float(r[i]) for i in angle_at] for r in body]).reshape(len(body), len(servos))
    except (ValueError, IndexError) as e:
        sys.exit(f"{path}: a row that is not all numbers ({e})")
    return servos, times, targets, angles


def numeric(model, name):
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        sys.exit(f"the model has no <numeric name=\"{name}\">: export it with `master export-mjcf`")
    start, size = model.numeric_adr[i], model.numeric_size[i]
    return model.numeric_data[start:start + size]


class Replay:
    """The episode in MuJoCo, one control step at a time."""

    def __init__(self, model, servos, period):
        self.model, self.data = model, mujoco.MjData(model)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, s) for s in servos]
        missing = [s for s, i in zip(servos, ids) if i < 0]
        if missing:
            sys.exit(f"the model has no joints {', '.join(missing)}: were the model and the controls exported together?")
        self.qpos = np.array([model.jnt_qposadr[i] for i in ids], dtype=int)
        self.actuators = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, s) for s in servos], dtype=int)
        self.k = float(numeric(model, "servo_stiffness")[0])
        self.d = float(numeric(model, "servo_damping")[0])
        self.top = numeric(model, "servo_max_speed")[: len(servos)] if servos else np.zeros(0)
        self.h = model.opt.timestep
        self.substeps = max(1, round(period / self.h))
        self.setpoint = np.zeros(len(servos))

    def reset(self):
        mujoco.mj_resetData(self.model, self.data)
        self.setpoint[:] = 0.0

    def angles(self):
        return self.data.qpos[self.qpos].copy()

    def step(self, target, each=None):
        """Drives the servos toward `target` for one control step; `each`
        is called after every MuJoCo step."""
        ctrl, self.setpoint = servo_ctrl(self.setpoint, target, self.top, self.d / self.k, self.h, self.substeps)
        for i in range(self.substeps):
            self.data.ctrl[self.actuators] = ctrl[i]
            mujoco.mj_step(self.model, self.data)
            if each:
                each()


def environment(name):
    """Whether a geom is the floor or an obstacle, not a part of the robot."""
    return name == "floor" or name.startswith("obstacle_")


def deepest_contact(model, data):
    """The deepest interpenetrations MuJoCo's collision pass finds in the
    current pose: {"self": two of the robot's parts, "environment": a part
    and the floor or an obstacle}, each (depth in m, first geom, second
    geom) or None."""
    deepest = {"self": None, "environment": None}
    for i in range(data.ncon):
        contact = data.contact[i]
        depth = -float(contact.dist)
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}" for g in (contact.geom1, contact.geom2)]
        kind = "environment" if any(environment(n) for n in names) else "self"
        if depth > 0 and (deepest[kind] is None or depth > deepest[kind][0]):
            deepest[kind] = (depth, *sorted(names, key=environment))
    return deepest


def overlap_report(deepest_per_step, limit):
    """Per kind of overlap (of two parts, of a part and the environment),
    the deepest over the steps and how many steps had one deeper than
    `limit` (m)."""
    report = {}
    for kind in ("self", "environment"):
        found = [(d[kind], k) for k, d in enumerate(deepest_per_step) if d[kind] is not None]
        worst = max(found, default=None, key=lambda x: x[0][0])
        report[kind] = {
            "deepest_mm": 1000 * worst[0][0] if worst else 0.0,
            "parts": list(worst[0][1:]) if worst else [],
            "step": worst[1] if worst else None,
            "steps_over_1mm": sum(1 for d, _ in found if d[0] > limit),
        }
    return report


def collide_at(model, scratch, qpos, pose):
    """MuJoCo's collision pass with the hinges at `pose`, on `scratch` (its
    own data, so the episode's solver state is untouched): the deepest
    overlap, as `deepest_contact`."""
    scratch.qpos[qpos] = pose
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_collision(model, scratch)
    return deepest_contact(model, scratch)


def interpenetration_in(replay, angles):
    """MuJoCo's collision pass in each of the poses `angles` (per control
    step, the hinges' angles), no dynamics involved."""
    scratch = mujoco.MjData(replay.model)
    return [collide_at(replay.model, scratch, replay.qpos, pose) for pose in angles]


def tracking(replay, targets, angles, servos):
    """MuJoCo's angles against pulvinus's, per servo, in degrees, and the
    overlaps of the robot's parts in pulvinus's poses and in MuJoCo's."""
    measured = []
    for target in targets:
        measured.append(replay.angles())
        replay.step(target)
    measured = np.array(measured).reshape(angles.shape)
    diff = np.degrees(measured - angles)
    return {
        "mujoco": mujoco.__version__,
        "control_steps": len(targets),
        "servos": [
            {"servo": s, "rms_degrees": float(math.sqrt(np.mean(diff[:, j] ** 2))), "max_degrees": float(np.abs(diff[:, j]).max())}
            for j, s in enumerate(servos)
        ],
        "overlap_in_pulvinus_poses": overlap_report(interpenetration_in(replay, angles), 0.001),
        "overlap_in_mujoco_poses": overlap_report(interpenetration_in(replay, measured), 0.001),
    }, measured


def write_motion(path, servos, times, targets, measured):
    """A motion as a control sequence: step, time, targets and angles."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["step", "time"] + [f"target_{s}" for s in servos] + [f"angle_{s}" for s in servos])
        for k, t in enumerate(times):
            out.writerow([k, repr(float(t))] + [repr(float(x)) for x in targets[k]] + [repr(float(x)) for x in measured[k]])


def master_binary(given):
    """The master binary: --master, else the repository's release build,
    else the PATH."""
    if given:
        return given
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "target", "release", "master")
    if os.access(here, os.X_OK):
        return here
    found = shutil.which("master")
    if not found:
        sys.exit("no master binary: build it (cargo build --release) or give --master")
    return found


def scores(master, genome, motion):
    """pulvinus's own evaluation of the genome, and the same scorer's on
    the motion file: each {fitness, light, energy, status}."""

    def evaluate(extra):
        done = subprocess.run([master, "evaluate", genome] + extra, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"master evaluate {genome} {' '.join(extra)} failed: {done.stderr.strip()}")
        e = json.loads(done.stdout)["evaluation"]
        return {k: e[k] for k in ("fitness", "light", "energy", "status")}

    return evaluate([]), evaluate(["--motion", motion])


def view(replay, targets, period):
    import mujoco.viewer

    with mujoco.viewer.launch_passive(replay.model, replay.data) as viewer:
        while viewer.is_running():
            replay.reset()
            for target in targets:
                if not viewer.is_running():
                    break
                start = time.perf_counter()
                replay.step(target)
                viewer.sync()
                time.sleep(max(0.0, period - (time.perf_counter() - start)))
            time.sleep(1.0)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="the robot as MJCF (master export-mjcf)")
    parser.add_argument("controls", help="its control sequence (master export-mjcf --controls)")
    parser.add_argument("--view", action="store_true", help="play it in MuJoCo's viewer")
    parser.add_argument("--json", action="store_true", help="print the tracking report as JSON")
    parser.add_argument("--genome", help="the genome file or best.json the model was exported from: score MuJoCo's motion beside pulvinus's")
    parser.add_argument("--master", help="the master binary that scores (default: target/release/master, else the PATH)")
    parser.add_argument("--motion-out", help="write MuJoCo's motion to this control sequence (CSV)")
    args = parser.parse_args()
    model = mujoco.MjModel.from_xml_path(args.model)
    servos, times, targets, angles = read_controls(args.controls)
    period = float(np.median(np.diff(times)))
    replay = Replay(model, servos, period)
    if args.view:
        view(replay, targets, period)
        return
    report, measured = tracking(replay, targets, angles, servos)
    motion = args.motion_out
    if args.genome:
        import tempfile

        motion = motion or os.path.join(tempfile.mkdtemp(prefix="mujoco-motion-"), "motion.csv")
    if motion:
        write_motion(motion, servos, times, targets, measured)
    if args.genome:
        ours, theirs = scores(master_binary(args.master), args.genome, motion)
        report["pulvinus_score"], report["mujoco_score"] = ours, theirs
        report["fitness_difference"] = (theirs["fitness"] - ours["fitness"]) / abs(ours["fitness"]) if ours["fitness"] else 0.0
    if args.json:
        json.dump(report, sys.stdout)
        print()
        return
    print(f"MuJoCo {report['mujoco']}, {report['control_steps']} control steps of {period:.4g} s")
    print("servo        RMS (deg)  largest (deg)")
    for s in report["servos"]:
        print(f"{s['servo']:<12} {s['rms_degrees']:9.4f}  {s['max_degrees']:13.4f}")
    for poses in ("pulvinus", "mujoco"):
        for kind, what in (("self", "two parts"), ("environment", "a part and the floor or an obstacle")):
            o = report[f"overlap_in_{poses}_poses"][kind]
            where = f" ({o['parts'][0]} in {o['parts'][1]}, step {o['step']})" if o["parts"] else ""
            print(f"in {poses}'s poses, {what} overlap by {o['deepest_mm']:.2f} mm at most{where}; {o['steps_over_1mm']} steps over 1 mm")
    if args.genome:
        ours, theirs = report["pulvinus_score"], report["mujoco_score"]
        print("             fitness      light     energy")
        print(f"pulvinus  {ours['fitness']:10.4f} {ours['light']:10.4f} {ours['energy']:10.4f}")
        print(f"MuJoCo    {theirs['fitness']:10.4f} {theirs['light']:10.4f} {theirs['energy']:10.4f}   (fitness {100 * report['fitness_difference']:+.2f} %)")


if __name__ == "__main__":
    main()
