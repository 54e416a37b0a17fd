"""The mission protocol of a vehicle that flies no missions: empty mission, fence and rally lists.

QGroundControl downloads all three at connect (InitialConnectStateMachine: mission, then fence
and rally when AUTOPILOT_VERSION has MISSION_FENCE / MISSION_RALLY): MISSION_REQUEST_LIST →
MISSION_COUNT with the same mission_type → (0 items) QGC sends MISSION_ACK and is done.
MAVSDK's mission plugins do the same on download.

Choices (https://mavlink.io/en/services/mission.html):
* upload of 0 items (QGC's "clear") → MISSION_ACK ACCEPTED: the list is empty, as asked;
* upload of n > 0 items → MISSION_ACK MAV_MISSION_NO_SPACE plus a STATUSTEXT saying why. The
  storage for items is 0, which is exactly what NO_SPACE says (PX4 answers an upload bigger
  than its storage so); QGC shows the error and keeps its plan, MAVSDK returns an error;
* MISSION_CLEAR_ALL → MISSION_ACK ACCEPTED (for MAV_MISSION_TYPE_ALL too);
* MISSION_SET_CURRENT → MISSION_CURRENT (seq 0, total 0, MISSION_STATE_NO_MISSION), the
  reply the protocol specifies, plus a STATUSTEXT: there is no item to make current;
* item requests (MISSION_REQUEST[_INT]) → MISSION_ACK MAV_MISSION_INVALID_SEQUENCE: there is
  no item n; unsolicited MISSION_ITEM[_INT] and the GCS's MISSION_ACK are ignored.
"""

from __future__ import annotations

from sitl_common.mavlink_io import mavlink, statustext_messages
from sitl_common.sim_protocol import FC_COMPONENT_ID, SYSTEM_ID

MISSION_TYPES: frozenset[int] = frozenset(
    {mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY}
)
_TYPE_NAMES = {mavlink.MAV_MISSION_TYPE_MISSION: "missions", mavlink.MAV_MISSION_TYPE_FENCE: "geofences",
               mavlink.MAV_MISSION_TYPE_RALLY: "rally points", mavlink.MAV_MISSION_TYPE_ALL: "plans"}


def mission_current() -> mavlink.MAVLink_mission_current_message:
    """MISSION_CURRENT of the empty mission."""
    return mavlink.MAVLink_mission_current_message(0, 0, mavlink.MISSION_STATE_NO_MISSION, 0)


class MissionProtocol:
    """Answers the mission protocol for our system/component; `handle(msg)` returns replies."""

    HANDLED = frozenset({"MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
                         "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ITEM",
                         "MISSION_ACK"})

    def __init__(self, system_id: int = SYSTEM_ID, component_id: int = FC_COMPONENT_ID) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self._statustext_id = 0

    def handle(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        kind = msg.get_type()
        if kind not in self.HANDLED:
            return []
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (
                mavlink.MAV_COMP_ID_ALL, self.component_id):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))

        if kind == "MISSION_REQUEST_LIST":
            if mission_type not in MISSION_TYPES:
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            return [mavlink.MAVLink_mission_count_message(sender[0], sender[1], 0, mission_type)]
        if kind == "MISSION_COUNT":
            if mission_type not in MISSION_TYPES:
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            if msg.count == 0:
                return [self._ack(sender, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
            return [self._ack(sender, mavlink.MAV_MISSION_NO_SPACE, mission_type),
                    *self._statustext(mavlink.MAV_SEVERITY_WARNING,
                                      f"Upload of {msg.count} items refused: this vehicle stores no "
                                      f"{_TYPE_NAMES[mission_type]}")]
        if kind == "MISSION_CLEAR_ALL":
            if mission_type not in MISSION_TYPES | {mavlink.MAV_MISSION_TYPE_ALL}:
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            return [self._ack(sender, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
        if kind == "MISSION_SET_CURRENT":
            return [mission_current(),
                    *self._statustext(mavlink.MAV_SEVERITY_WARNING,
                                      f"Mission item {msg.seq} cannot be made current: there is no mission")]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return [self._ack(sender, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        return []  # MISSION_ITEM[_INT] without an upload, or the GCS's MISSION_ACK

    def _ack(self, target: tuple[int, int], result: int, mission_type: int) -> mavlink.MAVLink_mission_ack_message:
        return mavlink.MAVLink_mission_ack_message(target[0], target[1], result, mission_type)

    def _statustext(self, severity: int, text: str) -> list[mavlink.MAVLink_message]:
        self._statustext_id += 1
        return list(statustext_messages(severity, text, self._statustext_id))
