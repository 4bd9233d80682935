//! Writes a canonical CSV flight in another log format, with the project's own writers:
//! `cargo run --release --example convert -- IN.csv OUT.{ulg,bin,tlog} [--copter33]`.
//! `--copter33` writes a DataFlash log with ArduCopter 3.3-3.6 field names (RATE `RllDes, Rll,
//! RllOut, PitDes, Pit, PitOut`, no FMTU); fixtures/regenerate.sh makes the fixture with it.

use std::collections::BTreeMap;

use vrft::log::dataflash::{write_named, FieldNames};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let old = args.get(3).map(String::as_str) == Some("--copter33");
    anyhow::ensure!(
        args.len() == 3 || (args.len() == 4 && old),
        "usage: convert IN.csv OUT.{{ulg,bin,tlog}} [--copter33]"
    );
    let s = vrft::signals::csv::read_path(std::path::Path::new(&args[1]))?.signals;
    let out = std::io::BufWriter::new(std::fs::File::create(&args[2])?);
    let names = if old {
        FieldNames::Copter33
    } else {
        FieldNames::Modern
    };
    match args[2].rsplit('.').next() {
        Some("ulg") if !old => vrft::log::ulog::write(&s, &BTreeMap::new(), out)?,
        Some("bin") => write_named(&s, &BTreeMap::new(), out, names)?,
        Some("tlog") if !old => vrft::log::tlog::write(&s, out)?,
        _ => anyhow::bail!("unknown output extension (--copter33 writes only .bin)"),
    }
    Ok(())
}
