//! Writes a canonical CSV flight in another log format, with the project's own writers:
//! `cargo run --release --example convert -- IN.csv OUT.{ulg,bin,tlog}`.

use std::collections::BTreeMap;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        args.len() == 3,
        "usage: convert IN.csv OUT.{{ulg,bin,tlog}}"
    );
    let s = vrft::signals::csv::read_path(std::path::Path::new(&args[1]))?.signals;
    let out = std::io::BufWriter::new(std::fs::File::create(&args[2])?);
    match args[2].rsplit('.').next() {
        Some("ulg") => vrft::log::ulog::write(&s, &BTreeMap::new(), out)?,
        Some("bin") => vrft::log::dataflash::write(&s, &BTreeMap::new(), out)?,
        Some("tlog") => vrft::log::tlog::write(&s, out)?,
        _ => anyhow::bail!("unknown output extension"),
    }
    Ok(())
}
