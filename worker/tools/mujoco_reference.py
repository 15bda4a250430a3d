#!/usr/bin/env python3
"""MuJoCo as an independent reference for the pulvinus simulator.

Reads jobs as JSON on stdin, writes results as JSON on stdout. A job is a
robot exported as MJCF by `pulvinus_worker::mjcf` (its general actuators are
the servo model) plus the joint targets of every control step. Each
control step the servo setpoint s slews toward the step's target at the
servo's top speed; at every MuJoCo step the actuator is fed
ctrl = s + (d/k)·ṡ, so its force is clamp(k·(s − q) + d·(ṡ − q̇), ±τmax),
the servo model and nothing else. Angles are recorded at each control step
before its targets apply, as the simulator measures them.

    {"jobs": [{"mjcf": "<mujoco …>", "joints": ["servo_1", …],
               "control_period": 0.05, "stiffness": 20, "damping": 0.5,
               "max_speed": [5.236, …], "targets": [[t_1, …], …]}]}
 -> {"mujoco": "4.0.1", "results": [{"angles": [[…], …],
               "contact_steps": n, "largest_angle": rad, "seconds": s}]}

contact_steps counts MuJoCo steps with any contact (robot and floor,
obstacle or itself); a robot with none touches nothing but its base.
"""

import json
import sys
import time

import mujoco
import numpy as np


def servo_ctrl(setpoint, target, top, d_over_k, h, substeps):
    """One control step of the servo model: the setpoint slews from
    `setpoint` toward `target` at `top` rad/s, then rests on it. Returns
    the actuator input of each of the `substeps` MuJoCo steps of length `h`
    (ctrl = s + (d/k)·ṡ) and the setpoint at the step's end."""
    # Times of the MuJoCo steps inside one control step, and the one after.
    ticks = np.arange(substeps + 1)[:, None] * h
    gap = target - setpoint
    path = setpoint + np.sign(gap) * np.minimum(top * ticks, np.abs(gap))
    rate = np.diff(path, axis=0) / h
    return path[:-1] + d_over_k * rate, path[-1]


def run(job):
    model = mujoco.MjModel.from_xml_string(job["mjcf"])
    data = mujoco.MjData(model)
    h = model.opt.timestep
    period = job["control_period"]
    substeps = max(1, round(period / h))
    # The top speed: one for every joint, or one per joint (a flower's
    # petals run faster than the servos).
    k, d, top = job["stiffness"], job["damping"], np.asarray(job["max_speed"], dtype=float)
    qpos = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)] for name in job["joints"]])
    actuators = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) for name in job["joints"]])
    n = len(job["joints"])
    setpoint = np.zeros(n)
    angles, contact_steps, largest = [], 0, 0.0
    start = time.perf_counter()
    for targets in job["targets"]:
        angles.append(data.qpos[qpos].tolist())
        target = np.array(targets, dtype=float)
        ctrl, setpoint = servo_ctrl(setpoint, target, top, d / k, h, substeps)
        for i in range(substeps):
            data.ctrl[actuators] = ctrl[i]
            mujoco.mj_step(model, data)
            if data.ncon:
                contact_steps += 1
        largest = max(largest, float(np.abs(data.qpos[qpos]).max(initial=0.0)))
    return {
        "angles": angles,
        "contact_steps": contact_steps,
        "largest_angle": largest,
        "seconds": time.perf_counter() - start,
    }


def main():
    jobs = json.load(sys.stdin)["jobs"]
    results = [run(job) for job in jobs]
    json.dump({"mujoco": mujoco.__version__, "results": results}, sys.stdout)


if __name__ == "__main__":
    main()
