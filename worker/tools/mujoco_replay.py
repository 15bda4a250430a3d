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
"""

import argparse
import csv
import json
import math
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


def tracking(replay, targets, angles, servos):
    """MuJoCo's angles against pulvinus's, per servo, in degrees."""
    measured = []
    for target in targets:
        measured.append(replay.angles())
        replay.step(target)
    diff = np.degrees(np.array(measured).reshape(angles.shape) - angles)
    return {
        "mujoco": mujoco.__version__,
        "control_steps": len(targets),
        "servos": [
            {"servo": s, "rms_degrees": float(math.sqrt(np.mean(diff[:, j] ** 2))), "max_degrees": float(np.abs(diff[:, j]).max())}
            for j, s in enumerate(servos)
        ],
    }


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
    args = parser.parse_args()
    model = mujoco.MjModel.from_xml_path(args.model)
    servos, times, targets, angles = read_controls(args.controls)
    period = float(np.median(np.diff(times)))
    replay = Replay(model, servos, period)
    if args.view:
        view(replay, targets, period)
        return
    report = tracking(replay, targets, angles, servos)
    if args.json:
        json.dump(report, sys.stdout)
        print()
        return
    print(f"MuJoCo {report['mujoco']}, {report['control_steps']} control steps of {period:.4g} s")
    print("servo        RMS (deg)  largest (deg)")
    for s in report["servos"]:
        print(f"{s['servo']:<12} {s['rms_degrees']:9.4f}  {s['max_degrees']:13.4f}")


if __name__ == "__main__":
    main()
