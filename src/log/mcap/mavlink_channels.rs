//! MCAP channels of raw MAVLink frames, handed to the MAVLink mapper.

/// The one place decoded MAVLink messages from MCAP channels leave this reader: into the same
/// mapping as the tlog reader (`crate::log::mavlink_map`).
pub(super) fn on_mavlink_message(
    mapper: &mut Option<crate::log::mavlink_map::MavlinkMapper>,
    only: Option<u8>,
    header: &mavlink::MavHeader,
    msg: &mavlink::dialects::ardupilotmega::MavMessage,
    t_s: f64,
) {
    let m = mapper.get_or_insert_with(|| crate::log::mavlink_map::MavlinkMapper::new(only));
    let Ok(sys) = u8::try_from(header.system_id) else {
        return;
    };
    m.push(sys, header.component_id, msg, t_s);
}
