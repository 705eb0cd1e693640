"""Env vs bare-physics throughput (issue: foundation, section 6).

Usage: python benchmarks/bench_env.py [--num-envs 1024] [--repeats 5]
Prints the run medians; the last line is `env_steps_per_s=<x> physics_steps_per_s=<y> ratio=<x/y>`.
Run it on an otherwise idle machine: these hosts are shared and noisy, so compare ratios from one run.
"""

import sys

from sparsewalk.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "env", *sys.argv[1:]]))
