//! The two-thread read ([`read_split`]) against the one-pass read, compared whole (every
//! series value, count, warning and marker, through `Debug`): split at every message boundary
//! of a log whose subscriptions change (a topic removed and added again under a new id, an
//! instance added late, a parameter change, a dropout, a logged warning, unsubscribed, short
//! and zero-stamped messages, arming and autotune states), and at several places of a log
//! written as `vrft sim` writes it and of the real logs in `../shared/real-logs`.

use super::*;
use crate::log::ulog::Writer;
use crate::signals::Signals;

const PATH: &str = "t.ulg";

fn one_pass(bytes: &[u8], opts: &ReadOptions) -> String {
    let mut counts = vec![0u32; 1 << 16];
    count_span(bytes, 16, usize::MAX, &mut counts, None);
    let mut inp = Whole {
        bytes,
        pos: 0,
        map: None,
        released: 0,
    };
    let len = bytes.len() as u64;
    format!(
        "{:?}",
        read_source(&mut inp, len, Path::new(PATH), opts, Some(&counts))
    )
}

/// The split read at the first boundary at or after `target`; None when the two passes do
/// not fit together (the reader then reads in one pass).
fn split(bytes: &[u8], target: usize, opts: &ReadOptions) -> Option<String> {
    match read_split(bytes, None, Path::new(PATH), opts, target) {
        Ok(Some(d)) => Some(format!("{:?}", Ok::<_, LogError>(d))),
        Ok(None) => None,
        Err(e) => Some(format!("{:?}", Err::<LogData, _>(e))),
    }
}

/// [`split`], which must fit.
fn two_pass(bytes: &[u8], target: usize, opts: &ReadOptions) -> String {
    split(bytes, target, opts).unwrap_or_else(|| panic!("the split at byte {target} was refused"))
}

/// Every message boundary after the file header.
fn boundaries(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut at = 16;
    while let Some(h) = bytes.get(at..at + 3) {
        out.push(at);
        at += 3 + u16::from_le_bytes([h[0], h[1]]) as usize;
    }
    out
}

fn payload(t: u64, v: &[f32]) -> Vec<u8> {
    let mut p = t.to_le_bytes().to_vec();
    for x in v {
        p.extend_from_slice(&x.to_le_bytes());
    }
    p
}

fn changing_log() -> std::io::Result<Vec<u8>> {
    let mut w = Writer::new(Vec::new(), 1000)?;
    w.format(
        "vehicle_angular_velocity",
        "uint64_t timestamp;float[3] xyz;",
    )?;
    w.format("vehicle_attitude", "uint64_t timestamp;float[4] q;")?;
    w.format(
        "vehicle_status",
        "uint64_t timestamp;uint8_t arming_state;uint8_t vehicle_type;",
    )?;
    w.format(
        "autotune_attitude_control_status",
        "uint64_t timestamp;uint8_t state;",
    )?;
    w.format("battery_status", "uint64_t timestamp;float voltage_v;")?;
    w.info_u32("ver_sw_release", 0x010e_0000)?;
    w.param_f32("MC_ROLLRATE_P", 0.15)?;
    let mut rates = w.subscribe("vehicle_angular_velocity", 0)?;
    let rates1 = w.subscribe("vehicle_angular_velocity", 1)?;
    let att = w.subscribe("vehicle_attitude", 0)?;
    let status = w.subscribe("vehicle_status", 0)?;
    let tune = w.subscribe("autotune_attitude_control_status", 0)?;
    let bat = w.subscribe("battery_status", 0)?;
    let mut att2 = None;
    for k in 0..240u64 {
        let t = 5000 + 4000 * k;
        let f = k as f32 * 0.01;
        w.data(rates, &payload(t, &[f.sin(), f.cos(), f]))?;
        if k % 3 == 0 {
            w.data(rates1, &payload(t, &[f, -f, 0.5]))?;
        }
        w.data(att, &payload(t, &[1.0, 0.01 * f.sin(), 0.02, f]))?;
        if let Some(a) = att2 {
            w.data(a, &payload(t + 7, &[1.0, 0.0, 0.01 * f, 0.0]))?;
        }
        if k % 10 == 0 {
            let armed = if (50..200).contains(&k) { 2 } else { 1 };
            let mut p = payload(t, &[]);
            p.extend_from_slice(&[armed, 1]);
            w.data(status, &p)?;
        }
        if k % 5 == 0 {
            let mut p = payload(t, &[]);
            p.push((k / 40) as u8);
            w.data(tune, &p)?;
        }
        if k % 7 == 0 {
            w.data(bat, &payload(t, &[15.0 - f]))?;
        }
        match k {
            100 => {
                w.unsubscribe(rates)?;
                w.data(rates, &payload(t, &[9.0, 9.0, 9.0]))?;
                rates = w.subscribe("vehicle_angular_velocity", 0)?;
            }
            150 => {
                w.param_f32("MC_ROLLRATE_P", 0.2)?;
                w.dropout(30)?;
                w.logged_string(4, t, "a warning")?;
                w.sync()?;
            }
            160 => {
                w.data(999, &payload(t, &[1.0]))?;
                w.data(att, &payload(0, &[1.0, 0.0, 0.0, 0.0]))?;
                w.data(att, &[1, 2, 3])?;
            }
            200 => att2 = Some(w.subscribe("vehicle_attitude", 2)?),
            _ => {}
        }
    }
    w.finish()
}

#[test]
fn a_split_at_any_message_gives_the_one_pass_read() {
    let bytes = changing_log().unwrap();
    for opts in [
        ReadOptions::default(),
        ReadOptions {
            instance: Some(2),
            ..ReadOptions::default()
        },
    ] {
        let want = one_pass(&bytes, &opts);
        assert!(want.contains("ParamChanged") && want.contains("Dropouts"));
        assert!(want.contains("Unsubscribed") && want.contains("ZeroTimestamps"));
        let all = boundaries(&bytes);
        assert!(all.len() > 500);
        for &at in all.iter().skip(1) {
            assert_eq!(two_pass(&bytes, at, &opts), want, "split at byte {at}");
            // a target inside a message splits at the next boundary
            assert_eq!(
                two_pass(&bytes, at - 1, &opts),
                want,
                "split before byte {at}"
            );
        }
    }
}

/// A log as `vrft sim` writes it ([`crate::log::ulog::write`]): six topics, sync markers.
#[test]
fn a_simulated_log_split_anywhere_reads_the_same() {
    let n = 3000;
    let mut s = Signals::zeros(n, 0.004, 12.5);
    for (i, c) in Channel::PAIR.iter().enumerate() {
        let col = s.get_mut(*c);
        for (k, v) in col.iter_mut().enumerate() {
            *v = ((k * (i + 1)) as f64 * 0.003).sin() * 0.2;
        }
    }
    let mut bytes = Vec::new();
    crate::log::ulog::write(&s, &BTreeMap::new(), &mut bytes).unwrap();
    let opts = ReadOptions::default();
    let want = one_pass(&bytes, &opts);
    for tenth in 1..10 {
        let got = two_pass(&bytes, bytes.len() / 10 * tenth, &opts);
        assert_eq!(got, want, "split at {tenth}/10");
    }
}

/// The `.ulg` files under `dir`, at any depth, sorted.
fn ulogs_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else if p.extension().is_some_and(|x| x == "ulg") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_real_logs_split_read_the_same() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/real-logs");
    if !root.is_dir() {
        eprintln!("skipped: {} is absent", root.display());
        return;
    }
    let files = ulogs_under(&root);
    assert!(!files.is_empty());
    let opts = ReadOptions::default();
    for f in files {
        let bytes = std::fs::read(&f).unwrap();
        let want = one_pass(&bytes, &opts);
        // appended data is read in one pass (its sections may go back in time)
        let appended = want.contains("the log has appended data");
        for tenth in 1..10 {
            match split(&bytes, bytes.len() / 10 * tenth, &opts) {
                Some(got) => assert_eq!(got, want, "{} split at {tenth}/10", f.display()),
                None => assert!(appended, "{}: split at {tenth}/10 refused", f.display()),
            }
        }
    }
}

/// A log whose topics change rate after the first third: the tail's room, guessed from the
/// rate before the split, is a quarter of what comes (the rest of its samples go behind its
/// part), or four times too much; a topic that starts only late has no messages before most
/// splits.
#[test]
fn a_split_whose_guessed_room_is_off_reads_the_same() -> Result<(), Box<dyn std::error::Error>> {
    let mut w = Writer::new(Vec::new(), 1000)?;
    w.format(
        "vehicle_angular_velocity",
        "uint64_t timestamp;float[3] xyz;",
    )?;
    w.format(
        "vehicle_rates_setpoint",
        "uint64_t timestamp;float roll;float pitch;float yaw;",
    )?;
    w.format(
        "vehicle_torque_setpoint",
        "uint64_t timestamp;float[3] xyz;",
    )?;
    let rates = w.subscribe("vehicle_angular_velocity", 0)?;
    let sp = w.subscribe("vehicle_rates_setpoint", 0)?;
    let torque = w.subscribe("vehicle_torque_setpoint", 0)?;
    for k in 0..600u64 {
        let t = 5000 + 1000 * k;
        let f = k as f32 * 0.01;
        let early = k < 200;
        if !early || k % 4 == 0 {
            w.data(rates, &payload(t, &[f, -f, 0.5 * f]))?;
        }
        if early || k % 4 == 0 {
            w.data(sp, &payload(t, &[f.sin(), f.cos(), f]))?;
        }
        if k >= 450 {
            w.data(torque, &payload(t, &[f, f, f]))?;
        }
    }
    let bytes = w.finish()?;
    let opts = ReadOptions::default();
    let want = one_pass(&bytes, &opts);
    for &at in boundaries(&bytes).iter().skip(1).step_by(7) {
        assert_eq!(two_pass(&bytes, at, &opts), want, "split at byte {at}");
    }
    Ok(())
}
