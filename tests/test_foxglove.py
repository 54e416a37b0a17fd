"""The live view and the Foxglove files (docs/foxglove.md): a real WebSocket client speaking
Foxglove's protocol watches a lockstep run of the three processes, every channel of the logs
decodes with its declared schema, the layout names only what the stack publishes."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import struct
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from sitl_common.mcap_log import LogFile, protobuf_class
from tests.support.processes import REPO

SHORT_S3 = REPO / "tests" / "scenarios" / "short_s3.toml"
FILES = ("plant.mcap", "fc.mcap", "ground.mcap")


class LiveClient(threading.Thread):
    """A Foxglove WebSocket client (subprotocol foxglove.sdk.v1, which foxglove-sdk's server
    speaks; the app offers it with the older foxglove.websocket.v1): subscribes to every channel
    as it is advertised, keeps (channel id, log time, payload) of each message."""

    def __init__(self, url: str, stop_after_messages: int | None = None) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.stop_after = stop_after_messages
        self.channels: dict[int, dict] = {}
        self.messages: list[tuple[int, int, bytes]] = []
        self.times: list[int] = []
        self.subprotocol: str | None = None
        self.connected = threading.Event()
        self.stop_event = threading.Event()
        self.error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ws = None

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported by the test
            self.error = exc
            self.connected.set()

    async def _main(self) -> None:
        import websockets

        async with websockets.connect(self.url, subprotocols=["foxglove.sdk.v1"], max_size=None,
                                      open_timeout=10) as ws:
            self.subprotocol = ws.subprotocol
            self._loop, self._ws = asyncio.get_running_loop(), ws
            self.connected.set()
            if self.stop_event.is_set():
                return
            # (One recv per frame, no timeout task each: the client is the stand-in viewer
            # bench/live_view.py measures beside the stack, so it should cost what a viewer costs.
            # stop() closes the connection from outside, which ends the loop.)
            try:
                await self._receive(ws)
            except websockets.ConnectionClosed:
                if not self.stop_event.is_set():
                    raise
                return  # (stop() closed it: how the closing handshake went is not the test's)
            if not self.stop_event.is_set() and self.stop_after is None:
                raise ConnectionError("the live server closed the connection")

    async def _receive(self, ws) -> None:
        subscriptions: dict[int, int] = {}
        async for frame in ws:
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for channel in op["channels"]:
                        self.channels[channel["id"]] = channel
                        sub_id = len(subscriptions) + 1
                        subscriptions[sub_id] = channel["id"]
                        subs.append({"id": sub_id, "channelId": channel["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == 0x01:  # Message Data: subscription id, log time, payload
                sub_id, t_ns = struct.unpack_from("<IQ", frame, 1)
                self.messages.append((subscriptions[sub_id], t_ns, bytes(frame[13:])))
                if self.stop_after is not None and len(self.messages) >= self.stop_after:
                    return  # disconnect mid-run
            elif frame[0] == 0x02:  # Time
                self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def stop(self) -> None:
        self.stop_event.set()
        loop, ws = self._loop, self._ws
        if loop is not None and ws is not None and self.is_alive() and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # (the loop ended meanwhile)
                loop.call_soon_threadsafe(lambda: loop.create_task(ws.close()))
        self.join(timeout=10)

    def by_topic(self) -> dict[str, list[tuple[int, bytes]]]:
        out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        for cid, t_ns, payload in self.messages:
            out[self.channels[cid]["topic"]].append((t_ns, payload))
        return out


def _file_messages(run: Path) -> dict[str, dict[int, set[bytes]]]:
    """topic → log time → the payloads logged at that time, over the three files."""
    out: dict[str, dict[int, set[bytes]]] = defaultdict(lambda: defaultdict(set))
    for name in FILES:
        log = LogFile(run / name)
        for topic in log.topics():
            _, rows = log._rows(topic)
            for (t_ns,), payload in zip(rows[:, 2:3].tolist(), log._payloads(rows)):
                out[topic][t_ns].add(payload)
    return out


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """The short Scenario 3 in lockstep watched live (hub in this process, the plant and FC
    forwarding to it), one client there from the start and disconnecting mid-run, one joining
    after the end; and the same run without a live view."""
    from ground.metrics import write_results
    from ground.processes import StackOptions
    from ground.runner import run_scenario
    from ground.scenario import load_scenario
    from sitl_common.live import LiveHub

    base = tmp_path_factory.mktemp("live")
    scenario = load_scenario(str(SHORT_S3))
    hub = LiveHub("127.0.0.1", 0)
    try:
        early, leaving = LiveClient(hub.url), LiveClient(hub.url, stop_after_messages=300)
        for client in (early, leaving):
            client.start()
            assert client.connected.wait(15) and client.error is None, client.error
        summary = run_scenario(scenario, "intsmc", base / "live", options=StackOptions(spin_s=0.0, live_url=hub.url))
        write_results(base / "live", scenario.paper)
        time.sleep(0.5)  # the last datagrams
        early.stop()
        leaving.stop()
        late = LiveClient(hub.url)
        late.start()
        assert late.connected.wait(15) and late.error is None, late.error
        deadline = time.monotonic() + 20
        expected = {t for name in FILES for t in LogFile(base / "live" / name).topics()
                    if LogFile(base / "live" / name).count(t)}
        while time.monotonic() < deadline and late.is_alive() and not expected <= set(late.by_topic()):
            time.sleep(0.2)
        time.sleep(0.5)
        late.stop()
    finally:
        hub.close()
    run_scenario(scenario, "intsmc", base / "plain", options=StackOptions(spin_s=0.0))
    write_results(base / "plain", scenario.paper)
    return {"run": base / "live", "plain": base / "plain", "early": early, "leaving": leaving, "late": late,
            "wall_s": summary["timing"]["wall_s"]}


def test_a_live_client_gets_every_channel_with_the_values_of_the_files(live_run):
    files = _file_messages(live_run["run"])
    early, late, leaving = live_run["early"], live_run["late"], live_run["leaving"]
    assert early.subprotocol == "foxglove.sdk.v1"
    for client in (early, late, leaving):
        assert client.error is None, client.error
    # Same topics, schemas and encodings as the files.
    logged = {}
    for name in FILES:
        for c in LogFile(live_run["run"] / name).channels.values():
            logged[c.topic] = (c.schema_name, c.message_encoding)
    advertised = {c["topic"]: (c["schemaName"], c["encoding"]) for c in early.channels.values()}
    assert advertised == logged
    # Every message either client got is one the files hold at that log time, byte for byte.
    for client in (early, leaving, late):
        for topic, messages in client.by_topic().items():
            for t_ns, payload in messages:
                assert payload in files[topic].get(t_ns, ()), (topic, t_ns)
    # During the run: the per-step channels came through decimated to 50 per second of wall
    # time at most (and once more per log chunk, ~4 per simulated second, so that a record
    # about to leave the queue is not missed), spread over the flight.
    during = early.by_topic()
    wall_s = live_run["wall_s"]
    for topic in ("/plant/state", "/fc/control", "/fc/control/norms", "/plant/scene/vehicle", "/tf"):
        times = sorted(t for t, _ in during[topic])
        assert 5 <= len(times) <= 50 * wall_s + 4 * 3.0 + 5, (topic, len(times), wall_s)
        assert times[-1] - times[0] > 1.5e9, topic
    # The viewer's clock follows simulated time (the server's Time messages).
    assert early.times and max(early.times) >= 2.9e9
    # A late viewer gets the current state of every channel that has messages, the static
    # world → ned transform, and the whole of each path.
    got = late.by_topic()
    for topic, messages in files.items():
        assert topic in got, topic
    tf_payloads = {p for _, p in got["/tf"]}
    assert any(b"world" in p for p in tf_payloads) and any(b"body" in p for p in tf_payloads)
    for topic in ("/plant/scene/flown_path", "/fc/scene/reference_path"):
        assert len(got[topic]) == sum(len(v) for v in files[topic].values()) >= 6, topic
    newest_state = max(t for t, _ in got["/plant/state"])
    assert newest_state >= max(files["/plant/state"]) - 0.1e9
    # The client that left mid-run changed nothing for the others: the first one kept receiving.
    assert 0 < len(leaving.messages) <= 300
    left_at = max(t for _, t, _ in leaving.messages)
    assert max(t for _, t, _ in early.messages) > left_at


def test_live_messages_decode_with_their_advertised_schemas(live_run):
    import jsonschema
    from mcap.records import Schema
    from mcap_ros1.decoder import DecoderFactory

    ros1 = DecoderFactory()
    client = live_run["late"]
    decoded_topics = set()
    for cid, t_ns, payload in client.messages:
        c = client.channels[cid]
        if c["schemaEncoding"] == "ros1msg":
            schema = Schema(id=cid, name=c["schemaName"], encoding="ros1msg", data=c["schema"].encode())
            message = ros1.decoder_for(c["encoding"], schema)(payload)
            assert message is not None
        elif c["schemaEncoding"] == "jsonschema":
            jsonschema.validate(json.loads(payload), json.loads(c["schema"]) if c["schema"] else {})
        else:
            assert c["schemaEncoding"] == "protobuf" and c["encoding"] == "protobuf"
            cls = protobuf_class(c["schemaName"], base64.b64decode(c["schema"]))
            update = cls.FromString(payload)
            assert update.entities, c["topic"]
        decoded_topics.add(c["topic"])
    assert "/plant/scene/vehicle" in decoded_topics and "/fc/control" in decoded_topics and "/fc/log" in decoded_topics


def test_every_logged_channel_decodes_with_its_declared_schema(live_run):
    # mcap's reader with a decoder per encoding built from each channel's own schema (ROS 1:
    # mcap-ros1-support; protobuf: google.protobuf from the FileDescriptorSet; JSON: checked
    # against its JSON schema), message for message what our reader reads.
    import jsonschema
    from mcap.reader import make_reader

    from sitl_common.mcap_log import read_messages
    from tests.support.logs import library_messages

    for name in FILES:
        path = live_run["run"] / name
        with open(path, "rb") as fh:
            for schema, channel, message in make_reader(fh).iter_messages():
                if channel.message_encoding == "json":
                    jsonschema.validate(json.loads(message.data), json.loads(schema.data) if schema.data else {})
        theirs = library_messages(path, log_time_order=False)
        assert {topic for topic, _, _ in theirs} == {t for t in LogFile(path).topics() if LogFile(path).count(t)}
        assert list(read_messages(path)) == theirs, name


def test_the_vehicle_scene_shows_the_fault_and_the_thrust(live_run):
    # The 3D scene in the plant's log: the rotor the scenario breaks turns from green to red
    # (μ = its effectiveness), its thrust arrow shrinks with it, at the fault's time.
    log = LogFile(live_run["run"] / "plant.mcap")
    scene = log.topic_messages("/plant/scene/vehicle")
    state = log.table("/plant/state")
    assert len(scene) == pytest.approx(3.0 / 0.04 + 1, abs=2)  # 25 Hz
    mu = state["effectiveness"]
    changed = [i for i in range(4) if mu[:, i].min() < 0.99]
    assert changed, "the short Scenario 3 breaks a rotor"
    i = changed[0]
    t_fault = state.t_ns[mu[:, i] < 0.99][0]
    from sitl_common.scene import mu_colour

    before = [m for t, m in scene if t < t_fault][-1]["entities"][0]
    after = [m for t, m in scene if t >= t_fault + 0.1e9][0]["entities"][0]
    healthy, broken = mu_colour(1.0), mu_colour(float(mu[-1, i]))
    assert before["cylinders"][i]["color"]["g"] == pytest.approx(healthy[1])
    assert after["cylinders"][i]["color"]["g"] == pytest.approx(broken[1])
    assert after["frame_id"] == "body" and after["frame_locked"] is True
    # Each arrow is the rotor's nominal thrust μ k ω² at that step, 0.15 m at a quarter of the
    # weight. (After the fault the damaged rotor speeds up and its thrust comes back: the
    # controller's compensation, the paper's Fig. 17.)
    from sitl_common.airframe import Airframe
    from sitl_common.scene import ARROW_HOVER_LENGTH_M

    af = Airframe()
    omega = state["rotor_speed_rad_s"]
    for t_ns, message in scene[::10]:
        k = int(np.searchsorted(state.t_ns, t_ns))
        assert state.t_ns[k] == t_ns
        for r in range(4):
            thrust = mu[k, r] * af.thrust_coeff_n_per_rad2_s2 * omega[k, r] ** 2
            length = message["entities"][0]["arrows"][r].get("shaft_length", 0.0)
            assert length == pytest.approx(ARROW_HOVER_LENGTH_M * thrust / (af.mass_kg * af.gravity_m_s2 / 4), rel=1e-5)


def test_the_vehicle_scenes_numbers_are_mu_colour_and_the_arrow_rule():
    """The compiled numbers of the vehicle scene (`vehicle_values_kernel`) are, bit for bit, the
    library's: `mu_colour` for each rotor's disc and arrow, whatever μ (outside [0, 1], NaN,
    ±inf), and an arrow ARROW_HOVER_LENGTH_M long at the hover thrust, none for a thrust that is
    not positive and finite."""
    from sitl_common.scene import ARROW_HOVER_LENGTH_M, VehicleScene, mu_colour

    scene = VehicleScene()
    hover = scene.hover_thrust_n
    for mu, thrust in (([1.0, 0.37, 0.0, 1e-9], [hover, 0.5 * hover, 0.0, 3.7 * hover]),
                       ([np.nan, 1.7, -0.2, np.inf], [np.nan, -1.0, np.inf, -np.inf])):
        out = scene.values(np.array(mu), np.array(thrust))
        for i in range(4):
            assert tuple(out[3 * i:3 * i + 3]) == mu_colour(mu[i]) == tuple(out[12 + 4 * i:15 + 4 * i])
            t = thrust[i]
            assert out[15 + 4 * i] == (ARROW_HOVER_LENGTH_M * t / hover if np.isfinite(t) and t > 0 else 0.0)


def test_the_live_view_does_not_change_the_run(live_run):
    from tests.support.logs import deterministic_messages

    a, b = live_run["run"], live_run["plain"]
    assert json.loads((a / "results.json").read_text()) == json.loads((b / "results.json").read_text())
    for name in FILES[:2]:
        assert deterministic_messages(a / name) == deterministic_messages(b / name), name


def test_the_layout_names_only_what_the_stack_publishes(live_run):
    from sitl_common.foxglove_layout import LAYOUT_PATH, layout_json

    text = LAYOUT_PATH.read_text()
    assert text == layout_json(), "stale: python -m sitl_common.foxglove_layout --write docs/foxglove/intsmc-sitl.json"
    layout = json.loads(text)
    topics: dict[str, list] = {}
    for name in FILES:
        log = LogFile(live_run["run"] / name)
        for topic in log.topics():
            topics[topic] = log.topic_messages(topic)[:1]
    named: list[tuple[str, str]] = []

    def walk(node) -> None:
        if isinstance(node, dict):
            if node.get("type") == "panel":
                config = node["config"]
                for topic in config.get("topics", {}):
                    named.append((topic, ""))
                for series in config.get("paths", []):
                    topic, _, field = series["value"].partition(".")
                    named.append((topic, field))
                if "topicToRender" in config:
                    named.append((config["topicToRender"], ""))
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(layout["content"])
    panels = json.dumps(layout)
    for kind in ("ThreeDee", "Plot", "StateTransitions", "Log"):
        assert f'"panelType": "{kind}"' in panels, kind
    assert len(named) > 20
    for topic, field in named:
        assert topic in topics, topic
        if not field:
            continue
        value = topics[topic][0][1]
        for part in field.replace("]", "").split("."):
            key, _, index = part.partition("[")
            value = value[key]
            if index:
                value = value[int(index)]
        assert isinstance(value, (int, float, str, bool)), (topic, field)


@pytest.mark.parametrize("args", [["plant_sitl", "run", "--live", "http://127.0.0.1:1"],
                                  ["fc", "--live", "ws://127.0.0.1:notaport"],
                                  ["plant_sitl", "run", "--no-log", "--live"]])
def test_a_bad_live_option_is_a_clear_error(args):
    result = subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "live" in result.stderr and result.stderr.count("\n") == 1, result.stderr


def test_an_interactive_session_is_watched_at_one_url(tmp_path):
    # No ground process: the FC serves the live view (port 0: any; its ports file says which),
    # the plant joins it at that URL; one client sees both processes' channels.
    from ground.processes import Managed, wait_for_file

    fc_ports, plant_port = tmp_path / "fc.ports", tmp_path / "plant.port"
    fc = Managed("fc", ["fc", "--plant-port-file", str(plant_port), "--gcs-local-port", "0", "--api-local-port", "0",
                        "--api-port", "0", "--gcs-port", "9", "--quiet", "--ports-file", str(fc_ports),
                        "--log-dir", str(tmp_path), "--live", "ws://127.0.0.1:0"], tmp_path)
    plant = client = None
    try:
        url = f"ws://127.0.0.1:{json.loads(wait_for_file(fc_ports, fc.proc, 300))['live']}"
        plant = Managed("plant", ["plant_sitl", "run", "--port", "0", "--port-file", str(plant_port), "--quiet",
                                  "--log-dir", str(tmp_path), "--live", url], tmp_path)
        client = LiveClient(url)
        client.start()
        assert client.connected.wait(15) and client.error is None, client.error
        deadline = time.monotonic() + 120
        wanted = {"/plant/state", "/fc/control", "/plant/scene/vehicle", "/tf"}
        while time.monotonic() < deadline and client.is_alive() and not wanted <= set(client.by_topic()):
            time.sleep(0.2)
        assert wanted <= set(client.by_topic()), (client.error, sorted(client.by_topic()), plant.stderr(), fc.stderr())
    finally:
        if client is not None:
            client.stop()
        for proc in (plant, fc):
            if proc is not None:
                proc.stop()
