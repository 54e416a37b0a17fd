"""The live view's cost on a lockstep flight (issue 13: at most 5 % slower): Scenario 3 with
INTSMC through `ground.runner.run_scenario` (the real plant, FC and ground over loopback UDP),
as `ground scenario --live` runs it (the hub in the ground's process, plant and FC forwarding to
it), in three variants interleaved repeat by repeat:

* no live view;
* live view, nobody watching;
* live view with one Foxglove WebSocket client subscribed to every channel from the start
  (tests/test_foxglove.py's client, in a process of its own as a viewer is).

Reported: the flight's real-time factor (simulated s / wall s of the scripted session) per
variant and its ratio to the no-live variant of the same repeat, the messages the viewer got,
and where the CPU went (plant + FC, the ground script with the hub, the viewer): on a machine
whose cores the lockstep pair already fills, a viewer's own CPU slows the run too.

    python bench/live_view.py [--repeats 3] [--duration 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import resource
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import REPO, machine  # noqa: E402


def cpu_s(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def viewer(url: str) -> None:
    """The viewer process: tests/test_foxglove.py's client subscribed to everything until its
    stdin closes, then one JSON line: what it got and the CPU it used."""
    from tests.test_foxglove import LiveClient

    client = LiveClient(url)
    client.start()
    if not client.connected.wait(15) or client.error is not None:
        raise SystemExit(f"viewer: cannot connect to {url}: {client.error}")
    print("ready", flush=True)
    started = cpu_s(resource.RUSAGE_SELF)  # (its imports and start-up are not a viewer's cost)
    sys.stdin.read()
    client.stop()
    print(json.dumps({"messages": len(client.messages), "topics": len(client.by_topic()),
                      "cpu_s": cpu_s(resource.RUSAGE_SELF) - started, "startup_cpu_s": started,
                      "error": repr(client.error) if client.error else None}), flush=True)


def run_once(variant: str, duration: float, out: Path) -> dict:
    from ground.processes import StackOptions
    from ground.runner import run_scenario
    from ground.scenario import load_scenario
    from sitl_common.live import LiveHub

    scenario = load_scenario("scenario3")
    hub = watcher = None
    options = StackOptions(spin_s=0.0)
    if variant != "no live view":
        hub = LiveHub("127.0.0.1", 0)
        options = StackOptions(spin_s=0.0, live_url=hub.url)
        if variant == "live view, one client watching":
            # In its own process, as a viewer is: its CPU is reported apart from the stack's.
            watcher = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--viewer", hub.url],
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
            ready, _, _ = select.select([watcher.stdout], [], [], 60)
            if not ready or watcher.stdout.readline().strip() != "ready":
                watcher.kill()
                raise RuntimeError("the viewer did not connect")
    own0, children0 = cpu_s(resource.RUSAGE_SELF), cpu_s(resource.RUSAGE_CHILDREN)
    seen = {"messages": 0, "topics": 0, "cpu_s": 0.0, "startup_cpu_s": 0.0}
    try:
        summary = run_scenario(scenario, "intsmc", out, duration_s=duration, options=options)
    finally:
        if watcher is not None:
            time.sleep(0.3)
            output, _ = watcher.communicate("", timeout=30)
            seen = json.loads(output.strip().splitlines()[-1])
        if hub is not None:
            hub.close()
    timing = summary["timing"]
    children = cpu_s(resource.RUSAGE_CHILDREN) - children0
    return {"rtf": timing["real_time_factor"], "session_wall_s": timing["session_wall_s"],
            # CPU of the whole run [s]: the plant and FC processes, this one (the ground script and
            # the hub), the viewer while it watched
            "cpu_stack_children_s": children - seen["cpu_s"] - seen["startup_cpu_s"],
            "cpu_ground_and_hub_s": cpu_s(resource.RUSAGE_SELF) - own0,
            "cpu_viewer_s": seen["cpu_s"],
            "messages": seen["messages"], "topics": seen["topics"]}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s of Scenario 3 (default 10)")
    parser.add_argument("--json", type=Path, help="write the raw numbers here")
    parser.add_argument("--viewer", metavar="URL", help=argparse.SUPPRESS)  # the viewer process
    args = parser.parse_args(argv)
    if args.viewer:
        viewer(args.viewer)
        return {}
    variants = ["no live view", "live view, nobody watching", "live view, one client watching"]
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    start = machine()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for v, name in enumerate(variants):
                r = run_once(name, args.duration, Path(tmp) / f"r{k}v{v}")
                runs[name].append(r)
                print(f"[{k + 1}/{args.repeats}] {name}: {r['rtf']:.2f}x real time, {r['messages']} live messages",
                      file=sys.stderr, flush=True)
    out = {"machine": start, "load_average_end": machine()["load_average"], "repeats": args.repeats,
           "command": f"run_scenario(scenario3, intsmc, duration {args.duration:g} s, spin 0)", "variants": {}}
    base = runs[variants[0]]
    for name, rs in runs.items():
        ratios = [r["rtf"] / b["rtf"] for r, b in zip(rs, base)]
        out["variants"][name] = {"rtf_median": statistics.median(r["rtf"] for r in rs),
                                 "rtf_ratio_median": statistics.median(ratios), "rtf_ratios": ratios,
                                 "messages_median": statistics.median(r["messages"] for r in rs),
                                 **{f"{k}_median": statistics.median(r[k] for r in rs)
                                    for k in ("cpu_stack_children_s", "cpu_ground_and_hub_s", "cpu_viewer_s")},
                                 "topics": max(r["topics"] for r in rs)}
    print("\n| variant | real-time factor (median) | vs no live view (median of per-repeat ratios) | live messages"
          " | CPU s: plant + FC | CPU s: ground + hub | CPU s: viewer |", file=sys.stderr)
    print("|---|---|---|---|---|---|---|", file=sys.stderr)
    for name, v in out["variants"].items():
        print(f"| {name} | {v['rtf_median']:.2f}× | {v['rtf_ratio_median']:.3f} | {v['messages_median']:.0f}"
              f" | {v['cpu_stack_children_s_median']:.2f} | {v['cpu_ground_and_hub_s_median']:.2f}"
              f" | {v['cpu_viewer_s_median']:.2f} |", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
