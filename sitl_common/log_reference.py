"""The channel reference of docs/logs.md, generated from a run's own log files: every channel of
plant.mcap, fc.mcap and ground.mcap with its encoding, schema and rate, and every field of the
fixed-layout (ROS 1) channels with its type, unit and meaning, read back from the schema the file
carries (so the reference is what Foxglove and `ground report` see, not a second description).

    python -m sitl_common.log_reference logs/<run>/<controller>  > reference.md
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from sitl_common.mcap_log import LogFile

FILES = ("plant.mcap", "fc.mcap", "ground.mcap")
_LINE = re.compile(r"^(?P<type>[\w/]+)(?:\[(?P<count>\d+)\])?\s+(?P<name>\w+)(?:\s+#\s*(?P<comment>.*))?$")
_UNIT = re.compile(r"^\[(?P<unit>[^\]]*)\]\s*(?P<doc>.*)$")


def ros1_fields(schema: str) -> list[tuple[str, str, str, str]]:
    """(dotted path, type[count], unit, doc) of every value field of a ROS 1 message definition
    as this project writes them (`sitl_common.records.Record.schema`), nested types flattened."""
    sections = schema.split("\n" + "=" * 80 + "\n")
    root, nested = sections[0], {}
    for section in sections[1:]:
        head, _, body = section.partition("\n")
        nested[head.removeprefix("MSG: ").strip()] = body

    def walk(text: str, prefix: str) -> list[tuple[str, str, str, str]]:
        out = []
        for line in text.splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            m = _LINE.match(line)
            if m is None:
                continue
            kind, count, name, comment = m["type"], m["count"], m["name"], (m["comment"] or "")
            if kind in nested:
                out += walk(nested[kind], f"{prefix}{name}.")
                continue
            if kind == "string":
                continue  # a constant (frame ids)
            unit, doc = "", comment
            if (u := _UNIT.match(comment)) is not None:
                unit, doc = u["unit"], u["doc"]
            out.append((prefix + name, f"{kind}[{count}]" if count else kind, unit, doc))
        return out

    return walk(root, "")


def _rate(t_ns: np.ndarray, duration_s: float) -> str:
    if t_ns.size == 0:
        return "—"
    if t_ns.size < 3:
        return f"{t_ns.size} in the run"
    hz = (t_ns.size - 1) / max(duration_s, 1e-9)
    return f"{hz:.0f} Hz" if hz >= 1 else f"{t_ns.size} in the run"


def markdown(run_dir: Path) -> str:
    """The reference section of docs/logs.md for the run in `run_dir`."""
    out = []
    for name in FILES:
        log = LogFile(run_dir / name)
        times = {c.topic: log.log_times(c.topic) for c in log.channels.values()}
        span = np.concatenate(list(times.values())) if times else np.zeros(0, np.int64)
        duration_s = float(span.max() - span.min()) / 1e9 if span.size else 0.0
        profile = log.metadata.get("log_profile", {}).get("profile", "default")
        out += [f"### {name}", "", f"Rates measured on a {duration_s:.0f} s run, log profile \"{profile}\".", "",
                "| topic | encoding | schema | rate |", "|---|---|---|---|"]
        ros1 = []
        for c in sorted(log.channels.values(), key=lambda c: c.topic):
            rate = _rate(times[c.topic], duration_s)
            out.append(f"| `{c.topic}` | {c.message_encoding} | `{c.schema_name}` | {rate} |")
            if c.message_encoding == "ros1":
                ros1.append(c)
        out.append("")
        for c in ros1:
            schema = c.schema_data.decode()
            heading = next((line[2:] for line in schema.splitlines() if line.startswith("# ")), "")
            out += [f"#### `{c.topic}` — `{c.schema_name}`", ""]
            if heading:
                out += [heading, ""]
            out += ["| field | type | unit | meaning |", "|---|---|---|---|"]
            out += [f"| `{path}` | {kind} | {unit or '—'} | {doc} |" for path, kind, unit, doc in ros1_fields(schema)]
            out.append("")
        for c in (c for c in sorted(log.channels.values(), key=lambda c: c.topic) if c.message_encoding == "json"):
            try:
                schema = json.loads(c.schema_data or b"{}")
            except ValueError:
                schema = {}
            keys = ", ".join(f"`{k}`" for k in schema.get("properties", {}))
            if keys:
                out.append(f"- `{c.topic}` (`{c.schema_name}`, JSON): {keys}")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run directory (plant.mcap, fc.mcap, ground.mcap)")
    args = parser.parse_args(argv)
    sys.stdout.write(markdown(args.run))
    return 0


if __name__ == "__main__":
    sys.exit(main())
