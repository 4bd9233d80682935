//! The MAVLink message → canonical channel mapping shared by the tlog reader and MAVLink
//! channels inside MCAP files (ATTITUDE, ATTITUDE_TARGET, ACTUATOR_CONTROL_TARGET, PID_TUNING,
//! NAMED_VALUE_FLOAT, HEARTBEAT).
