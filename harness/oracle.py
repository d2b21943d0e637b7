"""Independent reference implementation ("oracle") of docs/model.md: the diffusion field, sensors and actuators.

Standalone, single process, numpy only.  It deliberately imports nothing from the
project (diffmas, bus, plant, agents, recorder): it is the check on the distributed
implementation, written separately from it.

    simulate(cfg: dict) -> dict

cfg keys (default):
    duration (5.0), diffusivity (0.01), boundary ("neumann" | "dirichlet"),
    intervals (30), dt (0.002), integrator ("rk4" | "euler"),
    sources ([{position: [0.75, 0.35], rate: 20.0, decay: 1.0}]),
    clip_negative (True), grid (n -> n x n layout) or positions ([[x, y], ...]),
    mobile (True), kp (3.0), kv (1.0),
    spray_gain (Table II value for n x n groupings 1,2,3,4,9, else 324 / N robots),
    start_time (0.4), control_period (0.2),
    tie_tol (1e-12): two squared distances within tie_tol count as equal for the
        Voronoi tie rule (ties to the lower id).  This makes the rule mean what it says
        for the symmetric layouts, where the exact ties (2x2: x = 0.5; 4x4: x = 0.3,
        0.5, 0.7) are not ties in floating point.  tie_tol = 0 gives the plain
        float comparison.

Returned dict: t, P (len steps + 1, starting at t = 0, P = 0), P_max, t_max (first max),
P_final, P_integ (trapezoid), trajectories {str(i): [[t, x, y], ...] for t = 0 and every
step}, positions_final, plus a few extras (total_sprayed, steps, robot_count).
"""

import math

import numpy as np

TABLE_II_GAINS = {1: 320.0, 2: 81.0, 3: 36.0, 4: 20.25, 9: 4.0}

DEFAULT_SOURCES = [{"position": [0.75, 0.35], "rate": 20.0, "decay": 1.0}]


# ----------------------------------------------------------------------------- grid

def nearest_node(x, y, intervals):
    """Interior node (i, j), 1-based, nearest to (x, y), halves rounded up.

    Returns None when the nearest node is a boundary node (index 0 or `intervals`)."""
    h = 1.0 / intervals
    i = math.floor(x / h + 0.5)
    j = math.floor(y / h + 0.5)
    if i <= 0 or i >= intervals or j <= 0 or j >= intervals:
        return None
    return i, j


def laplacian(rho, h, boundary):
    """5-point Laplacian of the interior field rho[(i-1), (j-1)] (i is the x index)."""
    if boundary == "neumann":
        padded = np.pad(rho, 1, mode="edge")  # ghost = its interior neighbour
    elif boundary == "dirichlet":
        padded = np.pad(rho, 1, mode="constant", constant_values=0.0)  # ghost = 0
    else:
        raise ValueError(f"unknown boundary {boundary!r}")
    return (padded[2:, 1:-1] + padded[:-2, 1:-1] + padded[1:-1, 2:] + padded[1:-1, :-2]
            - 4.0 * rho) / (h * h)


# ----------------------------------------------------------------------------- layout

def grid_layout(n):
    """n x n layout; robot id = a * n + b, a the x index (outer loop)."""
    pts = []
    for a in range(n):
        for b in range(n):
            pts.append([(a + 1) / (n + 1), (b + 1) / (n + 1)])
    return pts


def default_gain(cfg, count):
    if "grid" in cfg and cfg["grid"] in TABLE_II_GAINS:
        return TABLE_II_GAINS[cfg["grid"]]
    return 324.0 / max(count, 1)


# ----------------------------------------------------------------------------- control

def voronoi_owner(sensor_xy, positions, tie_tol):
    """owner[k] = id of the robot whose discrete Voronoi cell holds sensor k.

    Nearest robot by squared distance; among (near-)equal distances the lowest id."""
    owner = np.empty(len(sensor_xy), dtype=int)
    for k in range(len(sensor_xy)):
        sx, sy = sensor_xy[k]
        d2 = [(sx - px) * (sx - px) + (sy - py) * (sy - py) for (px, py) in positions]
        best = min(d2)
        for r in range(len(positions)):
            if d2[r] <= best + tie_tol:
                owner[k] = r
                break
    return owner


def voronoi_owner_fast(sensor_xy, positions, tie_tol):
    """Vectorised voronoi_owner (same result; used by simulate for speed)."""
    p = np.asarray(positions, dtype=float)
    dx = sensor_xy[:, 0][:, None] - p[:, 0][None, :]
    dy = sensor_xy[:, 1][:, None] - p[:, 1][None, :]
    d2 = dx * dx + dy * dy
    best = d2.min(axis=1)
    ok = d2 <= best[:, None] + tie_tol
    return np.argmax(ok, axis=1)  # first True = lowest id


# ----------------------------------------------------------------------------- main

def simulate(cfg):
    cfg = dict(cfg or {})
    duration = float(cfg.get("duration", 5.0))
    k = float(cfg.get("diffusivity", 0.01))
    boundary = cfg.get("boundary", "neumann")
    intervals = int(cfg.get("intervals", 30))
    dt = float(cfg.get("dt", 0.002))
    integrator = cfg.get("integrator", "rk4")
    sources = cfg.get("sources", DEFAULT_SOURCES)
    clip = bool(cfg.get("clip_negative", True))
    mobile = bool(cfg.get("mobile", True))
    kp = float(cfg.get("kp", 3.0))
    kv = float(cfg.get("kv", 1.0))
    start_time = float(cfg.get("start_time", 0.4))
    control_period = float(cfg.get("control_period", 0.2))
    tie_tol = float(cfg.get("tie_tol", 1e-12))

    if "positions" in cfg and cfg["positions"] is not None:
        init = [[float(x), float(y)] for (x, y) in cfg["positions"]]
    elif "grid" in cfg and cfg["grid"] is not None:
        init = grid_layout(int(cfg["grid"]))
    else:
        init = []
    nrob = len(init)
    gain = float(cfg["spray_gain"]) if cfg.get("spray_gain") is not None else default_gain(cfg, nrob)

    h = 1.0 / intervals
    m = intervals - 1
    steps = int(round(duration / dt))
    n_start = int(round(start_time / dt))
    n_period = int(round(control_period / dt))

    # sensors: one on each interior node, flattened in the same (i, j) order as rho.ravel()
    sensor_xy = np.array([[i * h, j * h] for i in range(1, intervals) for j in range(1, intervals)])

    # sources: (node index into rho, rate, decay); sources on boundary nodes dropped
    src = []
    for s in sources:
        node = nearest_node(float(s["position"][0]), float(s["position"][1]), intervals)
        if node is not None:
            src.append((node[0] - 1, node[1] - 1, float(s["rate"]), float(s.get("decay", 1.0))))

    def source_field(t):
        f = np.zeros((m, m))
        for (a, b, rate, decay) in src:
            f[a, b] += rate * math.exp(-decay * t)
        return f

    def read(rho):
        return np.maximum(rho, 0.0) if clip else rho.copy()

    pos = np.array(init, dtype=float).reshape(nrob, 2)
    vel = np.zeros((nrob, 2))
    acc = np.zeros((nrob, 2))
    spray = np.zeros(nrob)

    rho = np.zeros((m, m))
    ts = [0.0]
    P = [0.0]
    traj = {str(r): [[0.0, float(pos[r, 0]), float(pos[r, 1])]] for r in range(nrob)}
    total_sprayed = 0.0

    for n in range(steps):
        t = n * dt

        # (1) control update from readings of rho(t_n) and own state at t_n
        if nrob and n >= n_start and (n - n_start) % n_period == 0:
            readings = read(rho).ravel()
            weights = readings if clip else np.maximum(readings, 0.0)
            owner = voronoi_owner_fast(sensor_xy, pos, tie_tol)
            for r in range(nrob):
                cell = owner == r
                if not cell.any():
                    c = pos[r].copy()
                    spray[r] = 0.0
                else:
                    w = weights[cell]
                    wsum = w.sum()
                    if wsum > 0.0:
                        c = (w[:, None] * sensor_xy[cell]).sum(axis=0) / wsum
                    else:
                        c = pos[r].copy()
                    spray[r] = gain * readings[cell].mean()
                if mobile:
                    acc[r] = kp * (c - pos[r]) - kv * vel[r]
                else:
                    acc[r] = 0.0

        # robot sprays, at nodes from positions at t_n, held over the step
        ctrl = np.zeros((m, m))
        for r in range(nrob):
            node = nearest_node(pos[r, 0], pos[r, 1], intervals)
            if node is not None:
                ctrl[node[0] - 1, node[1] - 1] -= spray[r]
                total_sprayed += spray[r] * dt

        def rhs(tt, u, ctrl=ctrl):  # this step's spray, bound here
            return k * laplacian(u, h, boundary) + source_field(tt) + ctrl

        # (2) PDE step
        if integrator == "rk4":
            k1 = rhs(t, rho)
            k2 = rhs(t + 0.5 * dt, rho + 0.5 * dt * k1)
            k3 = rhs(t + 0.5 * dt, rho + 0.5 * dt * k2)
            k4 = rhs(t + dt, rho + dt * k3)
            rho = rho + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        elif integrator == "euler":
            rho = rho + dt * rhs(t, rho)
        else:
            raise ValueError(f"unknown integrator {integrator!r}")

        # (3) bodies under the held acceleration, then clamp positions
        t1 = (n + 1) * dt
        for r in range(nrob):
            if mobile:
                pos[r] = pos[r] + vel[r] * dt + 0.5 * acc[r] * dt * dt
                vel[r] = vel[r] + acc[r] * dt
                pos[r] = np.clip(pos[r], 0.0, 1.0)
            traj[str(r)].append([t1, float(pos[r, 0]), float(pos[r, 1])])

        # (4) total pollution seen by the sensors
        ts.append(t1)
        P.append(float(read(rho).sum()))

    Parr = np.array(P)
    imax = int(np.argmax(Parr))
    integ = float(np.sum(0.5 * (Parr[1:] + Parr[:-1]) * np.diff(np.array(ts))))
    return {
        "t": ts,
        "P": P,
        "P_max": float(Parr[imax]),
        "t_max": float(ts[imax]),
        "P_final": float(Parr[-1]),
        "P_integ": integ,
        "trajectories": traj,
        "positions_final": [[float(x), float(y)] for (x, y) in pos],
        "total_sprayed": total_sprayed,
        "steps": steps,
        "robot_count": nrob,
        "rho_final": rho.tolist(),  # rho_final[i-1][j-1] at node (i h, j h)
    }


# ----------------------------------------------------------------------------- study

PAPER_TABLE_III = {
    "1x1 static": (100.0, 100.0, 100.0, 100.0),
    "2x2 static": (77.4, 74.9, 44.4, 68.5),
    "2x2 mobile": (71.0, 59.8, 32.0, 57.4),
    "3x3 static": (77.8, 74.3, 44.3, 68.5),
    "3x3 mobile": (71.1, 58.4, 23.5, 50.1),
    "4x4 static": (75.3, 72.3, 41.6, 65.9),
    "4x4 mobile": (68.2, 57.6, 16.7, 46.3),
    "9x9 static": (74.8, 73.1, 41.2, 65.5),
    "9x9 mobile": (72.3, 63.7, 30.2, 58.7),
}


def grouping_study(**overrides):
    """Runs the paper's groupings; returns {label: (result, seconds)}."""
    import time
    runs = [("1x1 static", 1, False)]
    for n in (2, 3, 4, 9):
        runs += [(f"{n}x{n} static", n, False), (f"{n}x{n} mobile", n, True)]
    out = {}
    for label, n, mob in runs:
        cfg = dict(grid=n, mobile=mob, spray_gain=TABLE_II_GAINS[n])
        cfg.update(overrides)
        t0 = time.perf_counter()
        res = simulate(cfg)
        out[label] = (res, time.perf_counter() - t0)
    return out


if __name__ == "__main__":
    import sys
    over: dict[str, float | str] = {}
    for arg in sys.argv[1:]:
        key, text = arg.split("=", 1)
        try:
            over[key] = float(text)
        except ValueError:
            over[key] = text
    study = grouping_study(**over)
    base = study["1x1 static"][0]
    keys = ("P_max", "t_max", "P_final", "P_integ")
    print(f"{'grouping':<11} {'oracle % of 1x1 static':>27} | {'paper Table III':>27} | {'sec':>5}")
    for label, (res, sec) in study.items():
        mine = [100.0 * res[q] / base[q] for q in keys]
        paper = PAPER_TABLE_III[label]
        print(f"{label:<11} " + " ".join(f"{v:6.1f}" for v in mine) + " | "
              + " ".join(f"{v:6.1f}" for v in paper) + f" | {sec:5.2f}")
    for label in ("1x1 static", "4x4 mobile"):
        res = study[label][0]
        print(f"{label} absolute: P_max={res['P_max']:.6g} t_max={res['t_max']:.4g} "
              f"P_final={res['P_final']:.6g} P_integ={res['P_integ']:.6g}")
