//! Hostile input end to end: one damaged time stamp in a real-format log cannot make the grid
//! long (it is dropped and reported; `tune` still gives the gains of the undamaged flight); an
//! MCAP chunk that decompresses to gigabytes is refused before it is decompressed; CSV files
//! with another separator, upper-case headers or overflowing values get messages that say so.

mod common;

use common::{sim_prbs, stderr, vrft};
use std::path::Path;
use std::process::{Command, Output};

/// Offsets of the timestamps of the ULog data messages ('D': u16 msg_id, then the u64
/// timestamp) of `bytes`, walking the ULog framing (16-byte header, then u16 size, u8 type).
fn ulog_data_stamps(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut at = 16;
    while at + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[at], bytes[at + 1]]) as usize;
        if bytes[at + 2] == b'D' {
            out.push(at + 3 + 2);
        }
        at += 3 + size;
    }
    out
}

/// Every number under `gains` of a `vrft tune --format json` output, in order.
fn gains(json: &[u8]) -> Vec<f64> {
    fn walk(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Number(n) => out.extend(n.as_f64()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            serde_json::Value::Object(m) => m.values().for_each(|x| walk(x, out)),
            _ => {}
        }
    }
    let v: serde_json::Value = serde_json::from_slice(json).unwrap();
    let mut out = Vec::new();
    walk(&v["gains"], &mut out);
    out
}

#[test]
fn a_u64_max_or_far_stamp_in_a_ulog_is_dropped_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean.ulg");
    let c = |p: &Path| p.to_str().unwrap().to_string();
    sim_prbs(&clean, &["-q"]);
    let bytes = std::fs::read(&clean).unwrap();
    let stamps = ulog_data_stamps(&bytes);
    assert!(stamps.len() > 40_000, "{} data messages", stamps.len());
    let tune = |p: &Path| vrft(&["tune", &c(p), "--format", "json"]);
    let want = tune(&clean);
    assert!(want.status.success(), "{}", stderr(&want));
    let far =
        1e11_f64 as u64 + u64::from_le_bytes(bytes[stamps[20_000]..][..8].try_into().unwrap());
    let max = (0..6).map(|j| ("max", stamps[20_000 + j], u64::MAX));
    for (name, at, stamp) in max.chain([
        ("last", *stamps.last().unwrap(), far), // +1e5 s
        ("flipped", stamps[30_000], 1 << 40),
    ]) {
        let mut bad = bytes.clone();
        bad[at..at + 8].copy_from_slice(&stamp.to_le_bytes());
        let p = dir.path().join(format!("{name}.ulg"));
        std::fs::write(&p, &bad).unwrap();
        let got = tune(&p);
        assert_eq!(got.status.code(), Some(0), "{name}: {}", stderr(&got));
        assert!(
            stderr(&got).contains("time stamp(s) dropped"),
            "{name}: {}",
            stderr(&got)
        );
        // one sample of one stream is gone: the gains barely move
        let (g, w) = (gains(&got.stdout), gains(&want.stdout));
        assert!(
            w.len() >= 12 && g.len() == w.len(),
            "{name}: {g:?} vs {w:?}"
        );
        let scale = w.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        for (a, b) in g.iter().zip(&w) {
            assert!((a - b).abs() <= 1e-3 * scale, "{name}: {g:?} vs {w:?}");
        }
        let i = vrft(&["inspect", &c(&p)]);
        assert!(
            stderr(&i).contains("dropped"),
            "{name}: inspect: {}",
            stderr(&i)
        );
    }
}

/// An MCAP file of one zstd chunk that honestly decompresses to `blocks` x 128 KiB of zeros
/// (zstd RLE blocks: 4 bytes each), declaring that size in its header: 34,000 blocks are a
/// 136 KB file that holds 4.5 GB.
fn zstd_bomb(blocks: usize) -> Vec<u8> {
    const BLOCK: u32 = 128 << 10;
    let mut z = vec![0x28, 0xB5, 0x2F, 0xFD, 0x00, 0x38]; // magic, no size, window 128 KiB
    for i in 0..blocks {
        let last = u32::from(i + 1 == blocks);
        let h = (BLOCK << 3) | (1 << 1) | last; // RLE block of BLOCK bytes
        z.extend_from_slice(&h.to_le_bytes()[..3]);
        z.push(0);
    }
    let record = |out: &mut Vec<u8>, op: u8, body: &[u8]| {
        out.push(op);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
    };
    let string = |b: &mut Vec<u8>, s: &str| {
        b.extend_from_slice(&(s.len() as u32).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
    };
    let mut f = b"\x89MCAP0\r\n".to_vec();
    let mut header = Vec::new();
    string(&mut header, "");
    string(&mut header, "bomb");
    record(&mut f, 0x01, &header);
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&1u64.to_le_bytes());
    chunk.extend_from_slice(&(blocks as u64 * u64::from(BLOCK)).to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes()); // no CRC
    string(&mut chunk, "zstd");
    chunk.extend_from_slice(&(z.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&z);
    record(&mut f, 0x06, &chunk);
    record(&mut f, 0x0F, &0u32.to_le_bytes());
    record(&mut f, 0x02, &[0; 20]);
    f.extend_from_slice(b"\x89MCAP0\r\n");
    f
}

#[test]
fn an_honest_zstd_bomb_is_refused_fast_with_the_limit_and_the_option() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bomb.mcap");
    let bytes = zstd_bomb(34_000);
    assert!(bytes.len() < 140_000, "{} bytes", bytes.len());
    std::fs::write(&p, &bytes).unwrap();
    for cmd in ["inspect", "tune"] {
        let t = std::time::Instant::now();
        let o = vrft(&[cmd, p.to_str().unwrap(), "-q"]);
        let secs = t.elapsed().as_secs_f64();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{cmd}: {e}");
        assert!(secs < 5.0, "{cmd}: {secs:.1} s");
        for want in [
            "zstd chunk record at byte 29 ",
            "declares 4456448000 bytes (4250 MiB)",
            "limit of 268435456 bytes (256 MiB)",
            "--max-chunk-mib 4250",
        ] {
            assert!(e.contains(want), "{cmd}: `{want}` not in: {e}");
        }
    }
    // Under a raised limit the same chunk is decompressed, bounded by what it declares.
    let small = dir.path().join("small.mcap");
    std::fs::write(&small, zstd_bomb(64)).unwrap();
    let refused = vrft(&["inspect", small.to_str().unwrap(), "--max-chunk-mib", "4"]);
    assert_eq!(refused.status.code(), Some(1), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("--max-chunk-mib 8"),
        "{}",
        stderr(&refused)
    );
    let read = vrft(&["inspect", small.to_str().unwrap(), "--max-chunk-mib", "8"]);
    assert!(
        !stderr(&read).contains("--max-chunk-mib"),
        "{}",
        stderr(&read)
    );
}

/// The fixture flight's CSV text with `edit` applied to its lines (header is line 0).
fn fixture_csv(edit: impl Fn(usize, &str) -> String) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/id_prbs.csv");
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .take(400)
        .enumerate()
        .map(|(i, l)| edit(i, l) + "\n")
        .collect()
}

fn csv_error(text: &str) -> String {
    vrft::signals::csv::read(text.as_bytes(), Path::new("f.csv"))
        .unwrap_err()
        .to_string()
}

#[test]
fn csv_messages_name_the_separator_the_case_and_the_overflowing_value() {
    // `;` separators with decimal commas, as a spreadsheet in a comma-decimal locale saves it.
    let semi = fixture_csv(|_, l| l.replace(',', ";").replace('.', ","));
    let e = csv_error(&semi);
    assert!(e.contains("column `time_s` is missing"), "{e}");
    assert!(
        e.contains("split by `;`") && e.contains("decimal commas"),
        "{e}"
    );
    let tabs = fixture_csv(|_, l| l.replace(',', "\t"));
    let e = csv_error(&tabs);
    assert!(e.contains("split by tabs"), "{e}");
    let upper = fixture_csv(|i, l| if i == 0 { l.to_uppercase() } else { l.into() });
    let e = csv_error(&upper);
    assert!(e.contains("found `TIME_S`: headers are lower case"), "{e}");
    // A header that is simply short of a column gets no hint.
    let short = fixture_csv(|i, l| {
        if i == 0 {
            l.replace("pitch_exc", "other")
        } else {
            l.into()
        }
    });
    let e = csv_error(&short);
    assert!(
        e.contains("`pitch_exc` is missing") && !e.contains("found"),
        "{e}"
    );
    // 1e308 is finite but overflows the regression: named at read, line and column.
    let big = fixture_csv(|i, l| {
        if i == 5 {
            let mut f: Vec<&str> = l.split(',').collect();
            f[2] = "1e308";
            f.join(",")
        } else {
            l.into()
        }
    });
    let e = csv_error(&big);
    assert!(
        e.contains("line 6, column `pitch` (3): `1e308` is too large"),
        "{e}"
    );
    // The same through `vrft tune`: exit 1 with that message.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.csv");
    std::fs::write(&p, &big).unwrap();
    let o = vrft(&["tune", p.to_str().unwrap(), "-q"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("line 6, column `pitch` (3)"),
        "{}",
        stderr(&o)
    );
}

/// Runs `vrft ARGS` under an address-space limit of `limit` bytes (RLIMIT_AS, set by the shell's
/// `ulimit -v` before it execs vrft).
fn vrft_limited(limit: u64, args: &[&str]) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {} && exec \"$0\" \"$@\"", limit >> 10))
        .arg(env!("CARGO_BIN_EXE_vrft"))
        .args(args)
        .output()
        .expect("run sh")
}

#[test]
fn every_format_normal_and_hostile_runs_in_bounded_address_space() {
    use std::collections::BTreeMap;
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/id_prbs.csv");
    let s = vrft::signals::csv::read_path(&p).unwrap().signals;
    // What the commands keep: 13 series of f64 per sample (raw and gridded both about that).
    let kept = (s.len() * 13 * 8) as u64;
    // 4x that plus a constant for the program, its threads' stacks and the allocator's arenas.
    let limit = 4 * kept + (384 << 20);
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for ext in ["ulg", "bin", "tlog", "mcap", "csv"] {
        let mut buf = Vec::new();
        match ext {
            "ulg" => vrft::log::ulog::write(&s, &BTreeMap::new(), &mut buf).unwrap(),
            "bin" => vrft::log::dataflash::write(&s, &BTreeMap::new(), &mut buf).unwrap(),
            "tlog" => vrft::log::tlog::write(&s, &mut buf).unwrap(),
            "mcap" => {
                let mut c = std::io::Cursor::new(Vec::new());
                vrft::log::mcap::write(&s, &mut c).unwrap();
                buf = c.into_inner();
            }
            _ => vrft::signals::csv::write(&s, &mut buf).unwrap(),
        }
        let n = buf.len();
        let mut put = |name: &str, bytes: &[u8]| {
            let f = dir.path().join(format!("{name}.{ext}"));
            std::fs::write(&f, bytes).unwrap();
            files.push(f);
        };
        put("normal", &buf);
        put("cut", &buf[..n / 3]);
        let mut run = buf.clone();
        run[n / 2..n / 2 + n / 8].fill(0xFF);
        put("run", &run);
        let mut stamps = buf.clone();
        for at in (64..n - 8).step_by(n / 7) {
            stamps[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        }
        put("stamps", &stamps);
    }
    let extra = [
        ("bomb.mcap", zstd_bomb(34_000)),
        ("fd.tlog", vec![0xFD; 20 << 20]),
        ("fe.tlog", vec![0xFE; 20 << 20]),
    ];
    for (name, bytes) in extra {
        let f = dir.path().join(name);
        std::fs::write(&f, bytes).unwrap();
        files.push(f);
    }
    for f in &files {
        for cmd in ["inspect", "tune"] {
            let o = vrft_limited(limit, &[cmd, f.to_str().unwrap(), "-q"]);
            assert!(
                matches!(o.status.code(), Some(0 | 1)),
                "{cmd} {} under {} MB: {:?}\n{}",
                f.display(),
                limit >> 20,
                o.status,
                stderr(&o)
            );
        }
    }
    // The normal files do tune under the limit.
    let normal = dir.path().join("normal.ulg");
    let o = vrft_limited(limit, &["tune", normal.to_str().unwrap(), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}
