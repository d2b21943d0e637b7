"""``diffmas analyze RUN.mcap [--out DIR]``: metrics.json and the plots from the file alone.

The plant's status and done messages are fed, in recorded order, to the same
:class:`diffmas.runs.collector.Collector` a live run uses, and the result goes through the
same :func:`diffmas.report.metrics.metrics_json`; the scenario and seed come from the
file's ``diffmas.run`` metadata, the launcher-side facts (agent processes, wall
times) from its ``diffmas.result`` metadata.  So every value equals the run's own
``metrics.json``, except ``wall_s.total``, which a live run stamps after plotting,
when the recording is already closed (the file has the launcher's total up to then).

A recording with ``diag/comm`` messages also gives ``comm.json`` and the radio's plots
(``comm-links.png``, ``comm-age.png``, ``comm-cells.png``; :mod:`diffmas.recorder.commdiag`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from diffmas.cli.verbs import guard, out_dir
from diffmas.exits import Exit

if TYPE_CHECKING:
    from diffmas.recorder.reader import Recording
    from diffmas.runs.collector import RunResult
    from diffmas.scenario.root import Scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="the MCAP file of a run")
    p.add_argument("--out", default=None, help="output directory (default: RUN-analysis/ beside the file)")
    p.add_argument("--no-plots", action="store_true", help="only metrics.json")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=main)


def recorded_scenario(rec: Recording) -> tuple[Scenario, dict[str, Any]]:
    """The scenario a recording's ``diffmas.run`` metadata holds, validated, and as recorded."""
    from diffmas.recorder.reader import BadRecording
    from diffmas.scenario.root import ScenarioError, scenario_from_dict

    raw = rec.run_meta.get("scenario")
    if not isinstance(raw, dict):
        raise BadRecording(f"{rec.path}: no scenario in its diffmas.run metadata "
                           "(nor did the plant's plant/scenario message reach the recorder)")
    try:
        return scenario_from_dict(raw, f"{rec.path} (diffmas.run metadata)"), raw
    except ScenarioError as exc:
        raise BadRecording(f"{rec.path}: its recorded scenario does not load in this version: {exc}") from None


def rebuild_result(rec: Recording) -> RunResult:
    """The run result, from the recorded status, done and rejected messages (same Collector;
    a recording made before the radio counters' renames is read in this version's names,
    :mod:`diffmas.recorder.legacy`)."""
    from diffmas.bus.messages import Done, Message, Status
    from diffmas.bus.transport import MemoryBus, MemoryHub
    from diffmas.recorder.legacy import upgrade
    from diffmas.runs.collector import Collector

    keys = rec.keys
    hub = MemoryHub()
    collector = Collector(MemoryBus(hub), keys)
    feed = MemoryBus(hub)
    renamed: dict[str, type[Message]] = {keys.status: Status, keys.done: Done}  # older recordings: field names of this version
    for ch, msg in rec.messages({keys.status, keys.done, keys.rejected, keys.obstacles}):
        cls = renamed.get(ch.topic)
        feed.publish(ch.topic, upgrade(cls, msg.data) if cls is not None else msg.data)
    hub.run()
    return collector.result


def analyze(path: str | Path) -> tuple[dict[str, Any], Scenario]:
    """metrics.json of the run a recording holds (plus ``complete``: whether it ends with the run)."""
    from diffmas.recorder.reader import BadRecording, open_recording
    from diffmas.report.metrics import metrics_json

    rec = open_recording(path)
    s, raw = recorded_scenario(rec)
    result = rebuild_result(rec)
    if not result.t:
        raise BadRecording(f"{rec.path}: holds no plant status messages ({rec.keys.status})")
    res_meta = rec.metadata.get("diffmas.result", {})
    wall = res_meta.get("wall_s")
    if not isinstance(wall, dict):
        wall = {}
    metrics = metrics_json(result, s, agent_processes=int(res_meta.get("agent_processes", 0) or 0), wall=dict(wall),
                           resolved=raw)
    metrics["complete"] = result.complete
    return metrics, s


@guard
def main(args: argparse.Namespace) -> Exit:
    from diffmas.recorder.commdiag import recorded_comm
    from diffmas.recorder.reader import open_recording
    from diffmas.report.output import write_json

    path = Path(args.recording)
    metrics, s = analyze(path)
    out = out_dir(Path(args.out) if args.out else path.with_name(path.stem + "-analysis"))
    complete = metrics.pop("complete")
    if not complete:
        print(f"diffmas analyze: {path}: the recording ends before the run did (no Done, or status missing); "
              "metrics cover what it holds", file=sys.stderr)
    write_json(out / "metrics.json", metrics)
    comm = recorded_comm(open_recording(path), s.n_agents)  # None: no diag/comm (older recordings)
    if comm is not None:
        write_json(out / "comm.json", comm.to_json())
    if not args.no_plots:
        from diffmas.report.plots import plot_comm, plot_pollution, plot_trajectories

        plot_pollution(metrics, out / "pollution.png")
        plot_trajectories(metrics, [src.position for src in s.plant.sources], out / "trajectories.png")
        from diffmas.report.obstacle_plots import plot_obstacles

        plot_obstacles(metrics, s, out)
        if comm is not None:
            plot_comm(comm, out, metrics["scenario"])
    if not args.quiet:
        print(f"{metrics['scenario']}: P_max {metrics['P_max']:.4f} at {metrics['t_max']:.3f} s, "
              f"P_final {metrics['P_final']:.4f}, P_integ {metrics['P_integ']:.4f} → {out}")
    return Exit.OK
