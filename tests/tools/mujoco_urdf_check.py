"""Loads an exported URDF in MuJoCo (as a lab would, to simulate the robot
elsewhere) and prints what MuJoCo made of it as JSON: bodies, joints with
their ranges, geoms, and the mass of the moving bodies (MuJoCo fuses the
base, fixed to the world, into the world body). Usage: mujoco_urdf_check.py
FILE.urdf
"""

import json
import sys

import mujoco

model = mujoco.MjModel.from_xml_path(sys.argv[1])
data = mujoco.MjData(model)
mujoco.mj_step(model, data)  # it also simulates
print(
    json.dumps(
        {
            "bodies": int(model.nbody),
            "joints": [model.joint(i).name for i in range(model.njnt)],
            "ranges": [list(map(float, r)) for r in model.jnt_range],
            "geoms": int(model.ngeom),
            "moving_mass": float(sum(model.body_mass[1:])),
        }
    )
)
