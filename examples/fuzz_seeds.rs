//! Writes the seed corpus of the fuzz targets (`fuzz/corpus/<format>/`): the first 200 rows of
//! the fixture flight `fixtures/id_prbs.csv` in each of the five formats, by vrft's own writers,
//! plus each file cut in half. `tests/mutants.rs` reads every seed through the readers.
//!
//! ```text
//! cargo run --release --example fuzz_seeds
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use vrft::signals::csv;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("fixtures/id_prbs.csv"))?;
    let cut: String = text.lines().take(201).flat_map(|l| [l, "\n"]).collect();
    let s = csv::read(cut.as_bytes(), Path::new("seed.csv"))?.signals;
    for ext in ["ulg", "bin", "tlog", "mcap", "csv"] {
        let mut buf = Vec::new();
        match ext {
            "ulg" => vrft::log::ulog::write(&s, &BTreeMap::new(), &mut buf)?,
            "bin" => vrft::log::dataflash::write(&s, &BTreeMap::new(), &mut buf)?,
            "tlog" => vrft::log::tlog::write(&s, &mut buf)?,
            "mcap" => {
                let mut c = std::io::Cursor::new(Vec::new());
                vrft::log::mcap::write(&s, &mut c)?;
                buf = c.into_inner();
            }
            _ => csv::write(&s, &mut buf)?,
        }
        let dir = root.join("fuzz/corpus").join(ext);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join(format!("flight.{ext}")), &buf)?;
        std::fs::write(dir.join(format!("half.{ext}")), &buf[..buf.len() / 2])?;
        println!("{}: {} bytes", dir.display(), buf.len());
    }
    Ok(())
}
