#!/usr/bin/env python3
"""Reference figures for `slam posegraph`: GTSAM's Levenberg-Marquardt on a 3-D g2o file.

    pip install gtsam
    python3 benches/gtsam_posegraph.py FILE.g2o [--repeat N]

Prints the initial and final cost (0.5 * sum of squared whitened errors of the between factors,
the prior that holds the first pose excluded) and the median solve time of N runs.
"""
import sys
import time

import gtsam


def main():
    path = sys.argv[1]
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 1
    graph, initial = gtsam.readG2o(path, True)
    between = gtsam.NonlinearFactorGraph(graph)
    first = min(initial.keys())
    prior = gtsam.noiseModel.Diagonal.Sigmas([1e-9] * 6)
    graph.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), prior))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
        times.append(time.perf_counter() - start)
    times.sort()
    print(f"{path}: {initial.size()} vertices, {between.size()} edges")
    print(f"initial cost {between.error(initial):.9e}")
    print(f"final cost   {between.error(result):.9e}")
    print(f"median solve time {times[len(times) // 2]:.3f} s over {repeat} runs")


if __name__ == "__main__":
    main()
