"""A diffmas agent written from docs/protocol.md and docs/model.md alone: the reference for
agents in other languages.

It imports zenoh, json and numpy, and from the standard library base64, sys and time —
nothing of diffmas —
and runs the built-in law (discrete Voronoi cell over the sensor mesh, spray gain × mean
reading in the cell, a = kp (c − p) − kv v) for one robot:

    diffmas run scenarios/paper/grouping-2x2-mobile.toml --external 1
    # prints "diffmas run: router tcp/127.0.0.1:PORT" and "diffmas run: run id RUN"
    python examples/agents/standalone_agent.py tcp/127.0.0.1:PORT RUN 1

What it covers: broadcast radios (comm.mode = "broadcast") with the plant's beacons
(comm.beacons = "plant"), beacon loss, latency and expiry, the discrete cell, no
sensor-sample loss and no obstacle avoidance; it refuses (exit 2) a scenario that
needs more.  Exit status: 0 after the run's Done, 1 if the plant refuses it.
"""

import base64
import json
import sys
import time

import numpy as np
import zenoh

PROTOCOL = 2
TIE_TOL = 1e-12
"""Squared distances this close count as equal (docs/model.md: the cell's tie rule)."""

# --- the law (docs/model.md) --------------------------------------------------------------
def sensor_mesh(intervals: int) -> np.ndarray:
    """(m², 2): sensor i·m + j at ((i+1) h, (j+1) h), h = 1/intervals, m = intervals − 1."""
    h = 1.0 / intervals
    r = np.arange(1, intervals) * h
    x, y = np.meshgrid(r, r, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel()])


def squared(sensors: np.ndarray, q: np.ndarray) -> np.ndarray:
    dx = sensors[:, 0] - q[0]
    dy = sensors[:, 1] - q[1]
    return dx * dx + dy * dy


def cell_of(sensors: np.ndarray, me: int, p: np.ndarray, ids: list, positions: list) -> np.ndarray:
    """(M,) bool: the sensors nearer to me than to every known robot; a tie (within
    TIE_TOL of the nearest) goes to the lower id."""
    d_me = squared(sensors, p)
    if not ids:
        return np.ones(len(sensors), dtype=bool)
    d = np.array([squared(sensors, np.asarray(q, dtype=float)) for q in positions])
    best = np.minimum(d_me, d.min(axis=0)) + TIE_TOL
    cell = d_me <= best
    lower = np.array(ids) < me
    if lower.any():
        cell &= d[lower].min(axis=0) > best
    return cell


HEARD = (("heard_from", "<u4"), ("heard_seq", "<u4"), ("heard_t", "<f8"), ("heard_position", "<f8"))
"""The AgentTick's packed beacon columns and their element types (docs/protocol.md)."""


def unpack(text: str, dtype: str) -> np.ndarray:
    """A packed column (base64 of little-endian values) → its values; ValueError if not
    whole values or (floats) not finite."""
    data = base64.b64decode(text, validate=True)
    size = np.dtype(dtype).itemsize
    if len(data) % size:
        raise ValueError(f"{len(data)} bytes is not a whole number of {size}-byte values")
    values = np.frombuffer(data, dtype=dtype)
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        raise ValueError("a packed value is NaN or infinite")
    return values


class Robot:
    def __init__(self, me: int, scenario: dict) -> None:
        agents, comm, plant = scenario["agents"], scenario["comm"], scenario["plant"]
        problems = [f"{k} = {v!r}" for k, v, ok in (
            ("comm.mode", comm["mode"], "broadcast"), ("comm.beacons", comm["beacons"], "plant"),
            ("agents.cell", agents["cell"], "discrete")) if v != ok]
        if scenario.get("obstacles") or comm["sensors"]["loss"]["model"] != "none" or comm["sensors"]["latency"] \
                or comm["sensors"]["jitter"] or agents.get("controller") or agents.get("overrides"):
            problems.append("obstacles, sensor-sample loss or delay, or another controller")
        if problems:
            raise ValueError("this agent implements the base law only; the scenario has " + ", ".join(problems))
        self.me = me
        self.kp, self.kv, self.gain = agents["kp"], agents["kv"], agents["spray_gain"]
        self.mobile = agents["mobile"]
        self.expiry = comm["expiry"]
        self.sensors = sensor_mesh(plant["intervals"])
        self.known: dict[int, tuple[int, float, tuple]] = {}
        """neighbour id → (seq, stamp t, position) of the newest beacon heard."""

    def decide(self, tick: dict) -> dict:
        """The command for one AgentTick (decoded JSON; its packed columns still base64)."""
        now = tick["t"]
        senders, seqs, stamps, where = (unpack(tick.get(name, ""), dtype) for name, dtype in HEARD)
        where = where.reshape(-1, 2)
        if not len(senders) == len(seqs) == len(stamps) == len(where):
            raise ValueError("heard_* columns of different lengths")
        heard = 0
        for a, q, t, pos in zip(senders.tolist(), seqs.tolist(), stamps.tolist(), where.tolist()):
            if a == self.me:
                continue
            heard += 1
            old = self.known.get(a)
            if old is None or q > old[0]:
                self.known[a] = (q, t, tuple(pos))
        for a in [a for a, (_s, t, _p) in self.known.items() if t < now - self.expiry - 1e-9]:
            del self.known[a]
        ids = sorted(self.known)
        readings = unpack(tick["sensors"], "<f8")
        p = np.asarray(tick["position"], dtype=float)
        cell = cell_of(self.sensors, self.me, p, ids, [self.known[a][2] for a in ids])
        idx = np.flatnonzero(cell)
        inside = readings[idx]
        size = len(idx)
        spray = self.gain * max(float(np.add.reduce(inside)) / size, 0.0) if size else 0.0
        w = np.maximum(inside, 0.0)
        wsum = float(np.add.reduce(w))
        tx, ty = [c / wsum for c in (w @ self.sensors[idx]).tolist()] if wsum > 0.0 else p.tolist()
        (px, py), (vx, vy) = p.tolist(), tick["velocity"]
        accel = [self.kp * (tx - px) - self.kv * vx, self.kp * (ty - py) - self.kv * vy] if self.mobile else [0.0, 0.0]
        rho = float(np.sqrt(squared(self.sensors[idx], p).max())) if size else 0.0
        return {"tick": tick["tick"], "t": now, "agent": self.me, "acceleration": accel, "spray": spray,
                "target": [tx, ty], "cell_size": size, "heard": heard, "known": ids,
                "known_seq": [self.known[a][0] for a in ids], "radius": rho + float(np.sqrt(rho * rho + TIE_TOL)),
                "certified": True, "cell": base64.b64encode(np.packbits(cell).tobytes()).decode("ascii"),
                "samples": len(readings)}


def say(line: str) -> None:
    print(f"standalone_agent: {line}", file=sys.stderr, flush=True)


START_S = 60.0
"""How long the agent waits for the plant, its subscription and its Welcome, s."""
HELLO_RETRY_S = 1.0
"""Say Hello again after this long without a Welcome, s."""
RUN_S = 24 * 3600.0
"""The longest run the agent waits through for Done, s (every wait is bounded)."""
POLL_S = 0.005


def within(receiver: "zenoh.Subscriber", seconds: float, what: str):
    """The next sample ``receiver`` gets within ``seconds``; TimeoutError naming ``what`` if none."""
    deadline = time.monotonic() + seconds
    while True:
        sample = receiver.try_recv()
        if sample is not None:
            return sample
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} within {seconds:g} s")
        time.sleep(POLL_S)


def welcome_for(welcome: "zenoh.Subscriber", me: int, seconds: float):
    """The plant's Welcome for robot ``me`` within ``seconds`` (decoded), or None."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        sample = welcome.try_recv()
        if sample is None:
            time.sleep(POLL_S)
            continue
        answer = json.loads(sample.payload.to_bytes())
        if answer.get("agent") == me:
            return answer
    return None


def main(argv: list) -> int:
    if len(argv) != 3 or not argv[2].isdigit():
        print("usage: standalone_agent.py ROUTER_ENDPOINT RUN_ID ROBOT_ID", file=sys.stderr)
        return 2
    endpoint, run, me = argv[0], argv[1], int(argv[2])
    prefix = f"diffmas/{run}"
    # Retry the router for up to 20 s (a loaded machine may take that long to accept).
    config = {"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 20000, "exit_on_failure": True,
                                            "retry": {"period_init_ms": 50, "period_max_ms": 1000}},
              "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
              # No shared-memory transport (the router has none): its handshake draws on a
              # machine-wide pool, and a client can hang in it until its connect timeout.
              "transport": {"shared_memory": {"enabled": False}}}
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    sequence: dict = {}
    pub_id = (me + 1) * 0x9E3779B97F4A7C15 % 2**64

    def put(key: str, message: dict, t=None) -> None:
        """Publish JSON with the bus attachment: (publisher id, per-key sequence[, t])."""
        seq = sequence.get(key, 0)
        sequence[key] = seq + 1
        fields = [("id", "<u8"), ("seq", "<u8")] + ([("t", "<f8")] if t is not None else [])
        att = np.array([(pub_id, seq) + ((t,) if t is not None else ())], dtype=fields).tobytes()
        # BLOCK, as every diffmas publisher (docs/protocol.md, Zenoh): a full queue waits, never drops.
        session.put(key, json.dumps(message, allow_nan=False), attachment=att,
                    congestion_control=zenoh.CongestionControl.BLOCK)

    robot: list = []
    answered = [-1]

    def on_tick(sample: "zenoh.Sample") -> None:
        """My AgentTick: everything for one tick; being sent one means I owe a command."""
        try:
            msg = json.loads(sample.payload.to_bytes())
            tick = int(msg["tick"])
            if not robot or msg["agent"] != me or tick <= answered[0]:
                return
            cmd = robot[0].decide(msg)
        except (ValueError, KeyError, TypeError):
            return  # not a tick to act on; the plant waits for a good command
        answered[0] = tick
        put(f"{prefix}/agent/{me}/cmd", cmd, msg["t"])

    # Subscriptions first, then the alive token (docs/protocol.md, readiness).
    session.declare_subscriber(f"{prefix}/agent/{me}/tick", on_tick)
    welcome = session.declare_subscriber(f"{prefix}/agent/{me}/welcome")
    done = session.declare_subscriber(f"{prefix}/clock/done")
    shutdown = session.declare_subscriber(f"{prefix}/clock/shutdown")
    tokens = [session.liveliness().declare_token(f"{prefix}/alive/agent/{me}")]
    plant = session.liveliness().declare_subscriber(f"{prefix}/alive/plant/0", history=True)
    say(f"robot {me}: connected to {endpoint}; waiting for the plant")
    try:
        within(plant, START_S, "the plant's alive token")
        # A client session sends a put only where it knows a subscriber: wait until this one
        # knows the plant's subscription to Hellos (Zenoh's matching status), then say Hello,
        # and again each second without a Welcome (docs/protocol.md, the handshake).
        hello = session.declare_publisher(f"{prefix}/agent/{me}/hello")
        deadline = time.monotonic() + START_S
        while not hello.matching_status.matching:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the plant's Hello subscription not seen within {START_S} s")
            time.sleep(POLL_S)
        answer = None
        for attempt in range(int(START_S)):
            put(f"{prefix}/agent/{me}/hello", {"agent": me, "protocol": PROTOCOL, "name": "standalone_agent.py"})
            say(f"robot {me}: said Hello (protocol {PROTOCOL}), attempt {attempt + 1}")
            answer = welcome_for(welcome, me, HELLO_RETRY_S)
            if answer is not None:
                break
        if answer is None:
            raise TimeoutError(f"no Welcome within {START_S} s")
    except TimeoutError as exc:
        print(f"standalone_agent: robot {me}: {exc}", file=sys.stderr)
        session.close()
        return 1
    if not answer["accepted"]:
        print(f"standalone_agent: refused: {answer['reason']}", file=sys.stderr)
        session.close()
        return 1
    try:
        robot.append(Robot(me, answer["scenario"]))
    except (ValueError, KeyError) as exc:
        print(f"standalone_agent: {exc}", file=sys.stderr)
        session.close()
        return 2
    tokens.append(session.liveliness().declare_token(f"{prefix}/ready/agent/{me}/pid0"))
    say(f"robot {me}: welcomed; ready in run {run}")
    try:
        within(done, RUN_S, "the run's Done")
    except TimeoutError as exc:
        print(f"standalone_agent: robot {me}: {exc}", file=sys.stderr)
        session.close()
        return 1
    put(f"{prefix}/diag/rejected", {"node": f"agent/{me}", "total": 0, "by_kind": {}})
    try:
        within(shutdown, START_S, "the run's Shutdown")
    except TimeoutError:
        pass  # Done was the run's end for this robot; the launcher's Shutdown is a courtesy
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
