"""Time one Revolve2 1.2.4 evaluation (a 5 s MuJoCo episode) on this machine.

What it measures: the wall time of Revolve2's own simulate call
(`simulate_scenes` with the MuJoCo `LocalSimulator`, headless, one process)
for one 5 s episode of a standard Revolve2 body with 15 modules and 8 hinges
driven by a standard CPG brain, under Revolve2's standard batch parameters
(`make_standard_batch_parameters`, only `simulation_time` set to 5 s: its
timestep, sampling and control frequencies are kept). That call is what one
evaluation costs in a Revolve2 experiment: it converts the robot to a MuJoCo
model, steps it, runs the brain at the control frequency and samples states.
Python start-up and imports are not timed.

Why: pulvinus' speed bench (worker/benches/evaluate.rs) divides its time per
evaluation by this figure, so both must come from the same machine in the same
run; a constant measured on another machine would say nothing. Run it through
time_revolve2.sh, which sets up the venv.

Output (stdout, one key=value a line; the last line is the one to parse):
    revolve2_version=...
    revolve2_body=...                   standard body used
    revolve2_modules=...                core included
    revolve2_hinges=...
    revolve2_timestep=...               MuJoCo step, s
    revolve2_control_frequency=...      brain calls per simulated second, Hz
    revolve2_sampling_frequency=...     state samples per simulated second, Hz
    revolve2_simulation_time=...        simulated seconds per episode
    revolve2_physics_steps_per_episode=...   mj_step calls, counted
    revolve2_reps=...
    revolve2_seconds_per_episode_min=...
    revolve2_seconds_per_step=...       median episode / steps (all included)
    revolve2_mj_step_seconds=...        time inside one mj_step (physics
                                        only), from the untimed warm-up
    revolve2_seconds_per_episode_median=...
Diagnostics (per-rep times, displacement) go to stderr.
"""

import argparse
import statistics
import sys
import time
import warnings
from importlib.metadata import version

# Revolve2's viewers import glfw, which warns that there is no X display.
# Headless runs open no window, so the warning is noise.
warnings.filterwarnings("ignore", module="glfw")

import mujoco
from revolve2.modular_robot import ModularRobot
from revolve2.modular_robot.body.base import ActiveHinge, Body
from revolve2.modular_robot.brain.cpg import BrainCpgNetworkNeighborRandom
from revolve2.modular_robot_simulation import ModularRobotScene, simulate_scenes
from revolve2.simulators.mujoco_simulator import LocalSimulator
from revolve2.experimentation.rng import make_rng
from revolve2.standards import fitness_functions, modular_robots_v1, modular_robots_v2, terrains
from revolve2.standards.simulation_parameters import make_standard_batch_parameters

# Standard bodies with exactly 8 hinges and 15 modules (core included):
# park_v1 and tinlicker_v1 (both core + 8 hinges + 6 bricks). No v2 body has
# 15: ant_v2 and spider_v2 have core + 8 hinges + 8 bricks, snake_v2 core + 8
# hinges + 7 bricks. park_v1 is the default.
DEFAULT_BODY = "park_v1"
SIMULATION_TIME = 5  # seconds per episode, as in pulvinus' evaluation


def make_body(name: str) -> Body:
    """A standard body by function name, e.g. park_v1 or ant_v2."""
    module = modular_robots_v2 if name.endswith("_v2") else modular_robots_v1
    factory = getattr(module, name, None)
    if factory is None or name in ("all", "get"):
        sys.exit(f"time_revolve2.py: no standard body named {name!r}")
    return factory()


def count_modules(body: Body) -> int:
    """Physical modules, core included. A v2 core's four attachment faces
    are modules in Revolve2's tree but not physical parts, so they are not
    counted: their children are."""

    def walk(module) -> int:
        own = 0 if type(module).__name__.startswith("AttachmentFace") else 1
        return own + sum(walk(child) for child in module.children.values())

    return walk(body.core)


def make_scene(body_name: str, seed: int) -> tuple[ModularRobotScene, ModularRobot]:
    """A fresh scene per episode, as a Revolve2 evaluator builds one per
    robot: the body on Revolve2's standard flat terrain, with a CPG brain of
    random weights (fixed by the seed) like Revolve2's examples."""
    body = make_body(body_name)
    brain = BrainCpgNetworkNeighborRandom(body=body, rng=make_rng(seed))
    robot = ModularRobot(body, brain)
    scene = ModularRobotScene(terrain=terrains.flat())
    scene.add_robot(robot)
    return scene, robot


def count_physics_steps(simulator, parameters, body_name: str, seed: int) -> tuple[int, float]:
    """Runs one untimed episode (it doubles as the warm-up) with mujoco.mj_step
    wrapped to count its calls and the time spent inside them: MuJoCo's
    physics alone, on the robot in real motion. (Stepping a robot whose motors
    rest is no substitute: it lies flat with ~30 contacts where the moving one
    has ~5.) Returns (steps, seconds per mj_step)."""
    calls = 0
    inside = 0.0
    real_step = mujoco.mj_step
    clock = time.perf_counter

    def counting_step(*args, **kwargs):
        nonlocal calls, inside
        calls += 1
        start = clock()
        real_step(*args, **kwargs)
        inside += clock() - start

    mujoco.mj_step = counting_step
    try:
        simulate_scenes(simulator, parameters, make_scene(body_name, seed)[0])
    finally:
        mujoco.mj_step = real_step
    return calls, inside / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=5, help="timed episodes (default 5)")
    parser.add_argument("--body", default=DEFAULT_BODY, help=f"standard body (default {DEFAULT_BODY})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the CPG weights")
    args = parser.parse_args()
    if args.reps < 1:
        parser.error("--reps must be at least 1")

    body = make_body(args.body)
    modules = count_modules(body)
    hinges = len(body.find_modules_of_type(ActiveHinge))

    parameters = make_standard_batch_parameters(simulation_time=SIMULATION_TIME)
    simulator = LocalSimulator(headless=True, num_simulators=1)

    steps, mj_step_seconds = count_physics_steps(simulator, parameters, args.body, args.seed)

    times = []
    for rep in range(args.reps):
        scene, robot = make_scene(args.body, args.seed)
        start = time.perf_counter()
        states = simulate_scenes(simulator, parameters, scene)
        elapsed = time.perf_counter() - start
        times.append(elapsed)
        moved = fitness_functions.xy_displacement(
            states[0].get_modular_robot_simulation_state(robot),
            states[-1].get_modular_robot_simulation_state(robot),
        )
        print(f"rep {rep + 1}: {elapsed:.4f} s, xy displacement {moved:.3f} m", file=sys.stderr)

    median = statistics.median(times)

    print(f"revolve2_version={version('revolve2-modular-robot')}")
    print(f"revolve2_body={args.body}")
    print(f"revolve2_modules={modules}")
    print(f"revolve2_hinges={hinges}")
    print(f"revolve2_timestep={parameters.simulation_timestep}")
    print(f"revolve2_control_frequency={parameters.control_frequency}")
    print(f"revolve2_sampling_frequency={parameters.sampling_frequency}")
    print(f"revolve2_simulation_time={parameters.simulation_time}")
    print(f"revolve2_physics_steps_per_episode={steps}")
    print(f"revolve2_reps={args.reps}")
    print(f"revolve2_seconds_per_episode_min={min(times):.4f}")
    print(f"revolve2_seconds_per_step={median / steps:.3e}")
    print(f"revolve2_mj_step_seconds={mj_step_seconds:.3e}")
    print(f"revolve2_seconds_per_episode_median={median:.4f}")


if __name__ == "__main__":
    main()
