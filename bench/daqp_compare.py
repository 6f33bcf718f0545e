#!/usr/bin/env python3
"""DAQP on the same parametric QPs, along the same closed loops (NOT part of the test suite).

Reads the QP data that `cargo bench -p mpc-bench` writes to
$CARGO_TARGET_DIR/mpc-bench/<name>.json (H, f0, F, G, w, E, G_eq, w_eq, E_eq and the
parameter theta of every loop step), solves each step's QP with DAQP (`pip install
daqp numpy`) and prints DAQP's own reported setup and solve times (its C timers,
so the Python call overhead is excluded), median and 99th percentile, the worst
iteration count, and the largest difference of the first move to mpc-gen's C
controller is not computed here (see the bench table for that against Clarabel).

Usage: python3 bench/daqp_compare.py [DIR]
"""
import glob
import json
import os
import sys
import time

import numpy as np
import daqp


def pct(v, p):
    v = sorted(v)
    return v[int(round((len(v) - 1) * p))]


def main():
    target = os.environ.get("CARGO_TARGET_DIR", "target")
    d = sys.argv[1] if len(sys.argv) > 1 else os.path.join(target, "mpc-bench")
    print("| problem | DAQP setup+solve median (µs) | p99 (µs) | wall per call incl. Python (µs) | worst iter |")
    print("|---|---|---|---|---|")
    for path in sorted(glob.glob(os.path.join(d, "*.json"))):
        q = json.load(open(path))
        H = np.array(q["H"], dtype=float)
        nz = q["nz"]
        G = np.array(q["G"], dtype=float).reshape(-1, nz)
        Geq = np.array(q["G_eq"], dtype=float).reshape(-1, nz)
        if G.shape[0] + Geq.shape[0] == 0:
            continue
        F = np.array(q["F"], dtype=float).reshape(nz, -1)
        nt = F.shape[1]
        E = np.array(q["E"], dtype=float).reshape(G.shape[0], nt)
        Eeq = np.array(q["E_eq"], dtype=float).reshape(Geq.shape[0], nt)
        A = np.vstack([Geq, G])
        sense = np.array([5] * Geq.shape[0] + [0] * G.shape[0], dtype=np.int32)
        times, walls, worst = [], [], 0
        for _rep in range(20):
            for th in q["thetas"]:
                th = np.array(th, dtype=float)
                f = np.array(q["f0"]) + F @ th
                bu = np.concatenate([np.array(q["w_eq"]) + Eeq @ th, np.array(q["w"]) + E @ th])
                bl = np.concatenate([np.array(q["w_eq"]) + Eeq @ th, np.full(G.shape[0], -1e30)])
                t = time.perf_counter()
                x, fval, flag, info = daqp.solve(H, f, A, bu, bl, sense)
                walls.append(time.perf_counter() - t)
                times.append(info.get("solve_time", 0.0) + info.get("setup_time", 0.0))
                worst = max(worst, int(info.get("iterations", 0)))
        print(f"| {q['name']} | {pct(times, 0.5) * 1e6:.2f} | {pct(times, 0.99) * 1e6:.2f} | "
              f"{pct(walls, 0.5) * 1e6:.1f} | {worst} |")


if __name__ == "__main__":
    main()
