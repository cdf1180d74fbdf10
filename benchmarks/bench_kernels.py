"""The physics kernels of one co-simulation step, in microseconds a call, here or in another
source tree (e.g. a checkout of an earlier release, to compare).

Prints the best of three timings of: the plant's right-hand side (paper robot), the PID law
and the reference's feed-forward at t = 1 s.

Run: python benchmarks/bench_kernels.py [--tree PATH]   (default: this repository)
"""
from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--tree", default=str(Path(__file__).resolve().parents[1]),
                    help="source tree whose components/ to time (default: this repository)")
args = parser.parse_args()
sys.path.insert(0, args.tree)

from components.physics import params, pid, plant, reference  # noqa: E402
from components.physics.params import PidGains  # noqa: E402

robot = params.RobotParams(l0=(3.0, 3.5, 3.2))
state = [0.5, -1.0, 0.25] + [0.0] * 9
inputs = [0.3, 0.2, 0.1, 0.0, 0.0, 0.0]
gains = PidGains()
setup = reference.ReferenceParams(robot=robot)


def best(call, number):
    return min(timeit.repeat(call, number=number, repeat=3)) / number * 1e6


print(f"tree: {args.tree}")
print(f"plant_rhs      {best(lambda: plant.plant_rhs(0.0, state, inputs, robot), 20000):7.2f} us")
print(f"pid_output     {best(lambda: pid.pid_output((0.1, 0.2, 0.3), (0.1, 0.1, 0.1), (0, 0, 0), (1, 1, 1), gains), 20000):7.2f} us")
print(f"feed_forward   {best(lambda: reference.feed_forward(1.0, setup), 5000):7.2f} us")
