"""Simulated sensors: ground truth in, IMU / magnetometer / barometer / GPS / odometry / rotor
speed readings out, in SI units and degrees. MAVLink encoding is the bridge's job."""

from plant_sitl.sensors.config import (
    HOME_ALT_AMSL_M,
    HOME_FIELD_NED_GAUSS,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    BaroConfig,
    GpsConfig,
    ImuConfig,
    MagConfig,
    OdometryConfig,
    RpmConfig,
    SensorConfig,
)
from plant_sitl.sensors.models import (
    TRUTH_POSITION,
    TRUTH_QUATERNION,
    TRUTH_RATE,
    TRUTH_ROTOR_SPEED,
    TRUTH_SIZE,
    TRUTH_SPECIFIC_FORCE,
    TRUTH_TIME,
    TRUTH_VELOCITY,
    GpsReading,
    GroundTruth,
    OdometryReading,
    SensorReadings,
    SensorSuite,
    isa_altitude_m,
    isa_pressure_hpa,
    wgs84_radii_m,
)

__all__ = [
    "HOME_ALT_AMSL_M", "HOME_FIELD_NED_GAUSS", "HOME_LAT_DEG", "HOME_LON_DEG",
    "BaroConfig", "GpsConfig", "ImuConfig", "MagConfig", "OdometryConfig", "RpmConfig", "SensorConfig",
    "TRUTH_POSITION", "TRUTH_QUATERNION", "TRUTH_RATE", "TRUTH_ROTOR_SPEED", "TRUTH_SIZE",
    "TRUTH_SPECIFIC_FORCE", "TRUTH_TIME", "TRUTH_VELOCITY",
    "GpsReading", "GroundTruth", "OdometryReading", "SensorReadings", "SensorSuite",
    "isa_altitude_m", "isa_pressure_hpa", "wgs84_radii_m",
]
