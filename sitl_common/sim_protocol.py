"""The plant ↔ flight-controller contract and the plant's simulation-control commands.

Everything both sides (and the ground script) must agree on, in one place. See docs/protocol.md.

Actuators (PX4's simulator protocol): when HIL_ACTUATOR_CONTROLS.mode has the armed bit,
controls[i] ∈ [0, 1] commands rotor i+1 (paper numbering) to
ω = ROTOR_SPEED_MIN + (ROTOR_SPEED_MAX − ROTOR_SPEED_MIN)·controls[i] rad/s; disarmed, rotors stop.

Simulation control (acknowledged with COMMAND_ACK by the plant):
- MAV_CMD_INJECT_FAILURE (420), standard: param1 = FAILURE_UNIT_SYSTEM_MOTOR (101),
  param2 = FAILURE_TYPE_OK (0) → μ = 1 or FAILURE_TYPE_OFF (1) → μ = 0, param3 = motor 1..4 (0 = all).
- SIM_CMD_ROTOR_EFFECTIVENESS (MAV_CMD_USER_1): param1 = rotor 1..4 (0 = all), param2 = μ ∈ [0, 1],
  param3 = effect time in simulated seconds (NaN, 0 or past = the next step).
- SIM_CMD_WIND (MAV_CMD_USER_2): param1..3 = constant wind N, E, D (m/s, velocity of the air
  mass), param4 = effect time (s).
- SIM_CMD_GUST (MAV_CMD_USER_3): param1 = axis 1 N / 2 E / 3 D (0 = clear all gusts),
  param2 = start time (s), param3 = duration (s), param4 = peak speed (m/s).
- MAV_CMD_INJECT_FAILURE (420) for the sensors: param1 = FAILURE_UNIT_SENSOR_GYRO (0), _ACCEL (1),
  _MAG (2), _BARO (3), _GPS (4) or _VIO (6, the ODOMETRY), param2 = FAILURE_TYPE (0 OK … 7
  INTERMITTENT), param3 = instance (0 = all, 1 = the one there is); now (docs/sensor-faults.md).
- SIM_CMD_SENSOR_FAULT (MAV_CMD_WAYPOINT_USER_1, 31000): the same fault at a time: param1..3 as
  MAV_CMD_INJECT_FAILURE, param4 = effect time in simulated seconds (what scenario files use).
- SIM_CMD_RESET (MAV_CMD_USER_4): back to the configured initial state, faults and runtime wind
  cleared; simulated time keeps running forward (the FC's clock never goes back).
Every accepted command's COMMAND_ACK carries in `result_param2` the simulated time, in ms, at
which it takes (or took) effect.

Scripted sessions (the FC, docs/scripted-runs.md):
- FC_CMD_SCRIPT_HOLD (MAV_CMD_USER_5): param1 = 1 open or extend a session with the clock held
  at param2 (ms of FC time: the FC answers no plant step after it), 0 = close the session.
  While a session is open, SET_POSITION_TARGET_LOCAL_NED.time_boot_ms is the FC time at which
  the setpoint applies.
"""

from __future__ import annotations

from sitl_common.mavlink_frames import MessageLayout
from sitl_common.mavlink_io import mavlink

# The per-step messages of the protocol, as the compiled codecs of both sides lay them out.
HIL_SENSOR = MessageLayout(mavlink.MAVLink_hil_sensor_message)
ODOMETRY = MessageLayout(mavlink.MAVLink_odometry_message)
RAW_RPM = MessageLayout(mavlink.MAVLink_raw_rpm_message)
HIL_GPS = MessageLayout(mavlink.MAVLink_hil_gps_message)
HIL_STATE_QUATERNION = MessageLayout(mavlink.MAVLink_hil_state_quaternion_message)
HIL_ACTUATOR_CONTROLS = MessageLayout(mavlink.MAVLink_hil_actuator_controls_message)

ROTOR_SPEED_MIN_RAD_S = 300.0
ROTOR_SPEED_MAX_RAD_S = 1200.0

# HIL_SENSOR.fields_updated (MAVLink HIL_SENSOR_UPDATED_FLAGS) by part: the plant clears a part's
# bits while its sensor is faulted (docs/sensor-faults.md), the FC keeps that part's last value.
FIELDS_ACCEL = 0x7
FIELDS_GYRO = 0x38
FIELDS_MAG = 0x1C0
FIELDS_BARO = 0x1A00  # abs pressure 0x200, pressure altitude 0x800, temperature 0x1000
FIELDS_ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO  # 0x1BFF: what the plant sends

ARMED_MODE_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128
HIL_MODE_FLAG = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1 (PX4 sets mode = 1 | 128 armed)
LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS.flags bit 1 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)

SYSTEM_ID = 1
FC_COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
# The plant is a component of the simulated vehicle, so a GCS reaches its SIM_* parameters
# through the FC's routing. MAVLink has no simulator component id; 25 is MAV_COMP_ID_USER1.
PLANT_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1

SIM_CMD_ROTOR_EFFECTIVENESS = mavlink.MAV_CMD_USER_1
SIM_CMD_WIND = mavlink.MAV_CMD_USER_2
SIM_CMD_GUST = mavlink.MAV_CMD_USER_3
SIM_CMD_RESET = mavlink.MAV_CMD_USER_4
SIM_CMD_SENSOR_FAULT = mavlink.MAV_CMD_WAYPOINT_USER_1
FC_CMD_SCRIPT_HOLD = mavlink.MAV_CMD_USER_5
PLANT_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_INJECT_FAILURE,
        SIM_CMD_ROTOR_EFFECTIVENESS,
        SIM_CMD_WIND,
        SIM_CMD_GUST,
        SIM_CMD_RESET,
        SIM_CMD_SENSOR_FAULT,
    }
)


def control_to_rotor_speed(control: float) -> float:
    """HIL_ACTUATOR_CONTROLS value → commanded rotor speed (rad/s), clamped to the limits."""
    c = min(1.0, max(0.0, control))
    return ROTOR_SPEED_MIN_RAD_S + (ROTOR_SPEED_MAX_RAD_S - ROTOR_SPEED_MIN_RAD_S) * c


def rotor_speed_to_control(speed_rad_s: float) -> float:
    """Inverse of `control_to_rotor_speed`, clamped to [0, 1]."""
    c = (speed_rad_s - ROTOR_SPEED_MIN_RAD_S) / (ROTOR_SPEED_MAX_RAD_S - ROTOR_SPEED_MIN_RAD_S)
    return min(1.0, max(0.0, c))


def rpm_from_rad_s(speed_rad_s: float) -> float:
    return speed_rad_s * 60.0 / (2.0 * 3.141592653589793)


def rad_s_from_rpm(rpm: float) -> float:
    return rpm * (2.0 * 3.141592653589793) / 60.0
