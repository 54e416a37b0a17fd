"""The ground's MAVLink client (ground/link.py) against a scripted FC socket in this process:
the history cursor cannot miss a reply, waits time out naming what they waited for, the queue
reading of waits without a cursor, commands re-sent, fast telemetry kept as rows."""

from __future__ import annotations

import threading

import pytest

from ground.link import FAST_TELEMETRY, GroundLink, LinkTimeout
from sitl_common.mavlink_frames import pack_message
from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink
from sitl_common.sim_protocol import FC_COMPONENT_ID, PLANT_COMPONENT_ID, SYSTEM_ID

GROUND_IDS = (255, 190)  # the link's system and component (what the FC addresses its answers to)


class FakeFc:
    """A socket that speaks as the FC (system 1, component 1) to a link's port."""

    def __init__(self, link: GroundLink) -> None:
        self.endpoint = UdpEndpoint()
        self.codec = make_codec(SYSTEM_ID, FC_COMPONENT_ID)
        self.link = link

    def send(self, *messages, codec=None) -> None:
        """All of `messages` in one datagram."""
        self.endpoint.send(b"".join(pack_message(m, codec or self.codec) for m in messages), self.link.endpoint.address)

    def heartbeat(self, custom_mode: int = 0):
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                 mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 3, 3)

    def received(self, timeout_s: float = 2.0) -> list:
        """The messages the link sent us, once at least one has arrived."""
        codec = make_codec(*GROUND_IDS)
        self.endpoint.sock.settimeout(timeout_s)
        try:
            data, _ = self.endpoint.sock.recvfrom(65535)
        finally:
            self.endpoint.sock.setblocking(False)
        return codec.parse_buffer(data) or []

    def close(self) -> None:
        self.endpoint.close()



def ack(command: int, result: int = mavlink.MAV_RESULT_ACCEPTED):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, *GROUND_IDS)


@pytest.fixture(params=["polled", "receiver thread"])
def link(request):
    """A link with nothing heard yet, in both ways of receiving: the ground's scripts poll in
    their own loop, the tests' peer has a receiver thread."""
    link = GroundLink(listen_port=0, fast_telemetry=False, heartbeat_period_s=None)
    if request.param == "receiver thread":
        link.start()
    yield link
    link.close()


@pytest.fixture
def fc(link):
    fake = FakeFc(link)
    fake.send(fake.heartbeat())
    link.connect(2.0)
    yield fake
    fake.close()


def test_two_waiters_for_the_same_reply_both_get_it(link, fc):
    """The reply is not taken from the history by the first waiter: the other, waiting for the
    same kind from its own cursor, sees it too (an inbox whose waiters delete what they take
    would leave it waiting for a reply that has come)."""
    cursor = link.mark()
    got: dict[str, object] = {}

    def waiter(name: str) -> None:
        got[name] = link.wait_for("COMMAND_ACK", 2.0, lambda a: a.command == 400, since=cursor)

    if link._thread is not None:  # both wait at once, in threads of their own
        threads = [threading.Thread(target=waiter, args=(name,)) for name in ("a", "b")]
        for t in threads:
            t.start()
        fc.send(ack(400))
        for t in threads:
            t.join(5.0)
    else:  # one thread receives: one waiter after the other
        fc.send(ack(400))
        waiter("a")
        waiter("b")
    assert got["a"] is got["b"] and got["a"].command == 400
    # Nor is it lost to a queue reader (a wait without a cursor) after them.
    assert link.wait_for("COMMAND_ACK", 2.0) is got["a"]


def test_a_reply_before_the_wait_is_not_missed(link, fc):
    cursor = link.mark()
    fc.send(ack(401), ack(402))
    assert link.wait_for("COMMAND_ACK", 2.0, lambda a: a.command == 402, since=cursor).command == 402
    # ... and the one before it is still there for whoever waits for it.
    assert link.wait_for("COMMAND_ACK", 2.0, lambda a: a.command == 401, since=cursor).command == 401


def test_a_wait_times_out_naming_what_it_waited_for(link, fc):
    with pytest.raises(LinkTimeout, match="no PARAM_VALUE from component 1 within 0.1 s"):
        link.wait_for("PARAM_VALUE", 0.1, since=link.mark(), component=FC_COMPONENT_ID)
    with pytest.raises(LinkTimeout, match="no FC time of 5000 ms"):
        link.wait_fc_time(5000, 0.1)
    with pytest.raises(LinkTimeout, match="STATUSTEXT containing 'nothing'"):
        link.wait_statustext("nothing", 0.1, since=link.mark())


def test_waits_without_a_cursor_read_a_queue_per_kind(link, fc):
    fc.send(*(fc.heartbeat(mode) for mode in (10, 11, 12)))
    link.wait_for("HEARTBEAT", 2.0, lambda m: m.custom_mode == 12, since=0)  # all three are here
    # connect() read the first heartbeat; these read the next ones, in order, none skipped.
    assert link.wait_for("HEARTBEAT", 2.0, keep=True).custom_mode == 10  # a look: the queue stays
    assert [link.wait_for("HEARTBEAT", 2.0).custom_mode for _ in range(3)] == [10, 11, 12]
    with pytest.raises(LinkTimeout):
        link.wait_for("HEARTBEAT", 0.1)


def test_command_is_resent_and_takes_the_answer_to_any_try(link, fc):
    tries: list[int] = []

    def fc_answers_the_second_try() -> None:
        while len(tries) < 2:
            tries.extend(m.command for m in fc.received() if m.get_type() == "COMMAND_LONG")
        fc.send(ack(tries[-1]))

    thread = threading.Thread(target=fc_answers_the_second_try)
    thread.start()
    result = link.command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500, timeout_s=3.0, retries=3)
    thread.join(5.0)
    assert tries == [mavlink.MAV_CMD_DO_SET_SERVO] * 2 and result.command == mavlink.MAV_CMD_DO_SET_SERVO


def test_command_ack_from_the_plant_through_the_fc(link, fc):
    plant = make_codec(SYSTEM_ID, PLANT_COMPONENT_ID)
    cursor = link.mark()
    fc.send(ack(31000), codec=plant)
    assert link.wait_for("COMMAND_ACK", 2.0, since=cursor).get_srcComponent() == PLANT_COMPONENT_ID
    with pytest.raises(LinkTimeout):
        link.wait_for("COMMAND_ACK", 0.1, since=cursor, component=FC_COMPONENT_ID)


def test_the_history_is_bounded_and_says_what_it_dropped(fc):
    link = fc.link
    link.limit = 10
    for k in range(30):
        cursor = link.mark()
        fc.send(ack(k))
        link.wait_for("COMMAND_ACK", 2.0, since=cursor)
    assert len(link.history) <= 11 and link.first > 0
    with pytest.raises(LookupError, match="no longer held"):
        link.messages("COMMAND_ACK", 0)
    # A queue reader starts at the oldest message held.
    assert link.wait_for("COMMAND_ACK", 2.0).peer_index == link.first


def test_fast_telemetry_rows_in_the_history():
    link = GroundLink(listen_port=0, heartbeat_period_s=None)
    fc = FakeFc(link)
    try:
        rows: list[tuple[str, int]] = []
        link.telemetry_listeners.append(lambda layout, block: rows.append((layout.name, len(block))))
        fc.send(fc.heartbeat())
        link.connect(2.0)
        positions = [mavlink.MAVLink_local_position_ned_message(1000 + 20 * k, k, 0, -2, 0, 0, 0) for k in range(3)]
        attitude = mavlink.MAVLink_attitude_message(1060, 0.1, 0, 0, 0, 0, 0)
        text = mavlink.MAVLink_statustext_message(6, b"hello", 0, 0)
        fc.send(*positions, attitude, text)
        got = [link.wait_for("LOCAL_POSITION_NED", 2.0) for _ in range(3)]
        assert [m.x for m in got] == [0.0, 1.0, 2.0]  # each row, in order
        assert all((m.get_srcSystem(), m.get_srcComponent()) == (SYSTEM_ID, FC_COMPONENT_ID) for m in got)
        assert link.latest("ATTITUDE").roll == pytest.approx(0.1)
        assert link.fc_time_ms == 1060 and link.statustexts() == [("hello", 1060)]
        assert rows == [(FAST_TELEMETRY[0].name, 3), (FAST_TELEMETRY[1].name, 1)]
    finally:
        fc.close()
        link.close()
