//! The canonical CSV read cut at line boundaries into one piece per thread gives what one piece
//! gives and what the general (`csv` crate) path gives: the same record or the same error, with
//! the same line number, for a `vrft sim` file and for copies of it edited where the pieces
//! meet (at the middle line, where two threads cut it) and inside either half: CRLF line ends,
//! a quoted field, a comment or an empty line, a field that is no number, a short row, time
//! going back across the cut, a gap over 2.5 samples; and the `vrft` binary reports the same on
//! one thread and on two.

mod common;

use std::path::Path;

use vrft::signals::csv;

/// The file's lines (without their `\n`) and the index of the line two threads cut it after
/// (the body's first line break at or after its middle).
fn lines_and_cut(text: &str) -> (Vec<String>, usize) {
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    let head = lines[0].len() + 1;
    let mid = head + (text.len() - head).div_ceil(2);
    let mut at = 0;
    let mut k = 0;
    while at < mid {
        at += lines[k].len() + 1;
        k += 1;
    }
    (lines, k)
}

/// The read of `bytes` by the split path (`read_bytes`) and by the general path (`read`): the
/// same record (every field through its `Debug` text) or the same message; returns the message
/// of an error.
fn same_both_ways(bytes: &[u8]) -> Option<String> {
    let path = Path::new("f.csv");
    let show = |r: Result<csv::CsvRecord, csv::CsvError>| {
        r.map(|r| format!("{r:?}")).map_err(|e| e.to_string())
    };
    let split = show(csv::read_bytes(bytes, path, &|_| {}));
    assert_eq!(split, show(csv::read(bytes, path)));
    split.err()
}

/// A `vrft sim` CSV of 20 s per axis (about 3 MB) in a fresh directory: the directory, the
/// file and its text.
fn sim_csv(name: &str) -> (common::Scratch, std::path::PathBuf, String) {
    let dir = common::tmpdir("csvsplit", name);
    let path = dir.join("f.csv");
    common::sim(&path, &["--experiment", "prbs", "--duration", "20"]);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.len() > 1 << 20, "a file of several pieces");
    (dir, path, text)
}

/// `vrft inspect --format json FILE` with `VRFT_THREADS=threads`: exit code, stdout, stderr.
fn inspect(path: &Path, threads: &str) -> (Option<i32>, Vec<u8>, Vec<u8>) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args(["inspect", "--format", "json"])
        .arg(path)
        .env("VRFT_THREADS", threads)
        .output()
        .unwrap();
    (o.status.code(), o.stdout, o.stderr)
}

#[test]
fn the_split_read_is_the_one_piece_read_and_the_general_read() {
    let (_dir, _, text) = sim_csv("edits");
    let (lines, cut) = lines_and_cut(&text);
    let n = lines.len();
    let join = |v: &[String]| v.join("\n") + "\n";
    let edit = |k: usize, f: &dyn Fn(&str) -> String| {
        let mut v = lines.clone();
        v[k] = f(&v[k]);
        join(&v)
    };
    // the line with its second field (`roll`) replaced
    let roll = |l: &str, with: &dyn Fn(&str) -> String| {
        let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
        f[1] = with(&f[1]);
        f.join(",")
    };
    assert_eq!(same_both_ways(text.as_bytes()), None);
    // where the two threads cut, just before and after it, and inside either half
    let places = [cut - 1, cut, cut + 1, n / 4, 3 * n / 4];
    for &k in &places {
        let line = k + 1;
        let cases: Vec<(String, Option<String>)> = vec![
            (text.replace('\n', "\r\n"), None),
            (edit(k, &|l| format!("# a comment\n{l}")), None),
            (edit(k, &|l| format!("\n{l}")), None),
            (edit(k, &|l| roll(l, &|v| format!("\"{v}\""))), None),
            (
                edit(k, &|l| roll(l, &|_| "x".into())),
                Some(format!("line {line}, column `roll`")),
            ),
            (
                edit(k, &|l| l.rsplit_once(',').unwrap().0.to_string()),
                Some(format!("line {line}: the row has")),
            ),
            (
                edit(k, &|l| roll(l, &|_| "NaN".into())),
                Some(format!("line {line}, column `roll`")),
            ),
        ];
        for (i, (c, want)) in cases.iter().enumerate() {
            let got = same_both_ways(c.as_bytes());
            match (want, &got) {
                (None, None) => {}
                (Some(w), Some(g)) => assert!(g.contains(w.as_str()), "case {i} at {k}: {g}"),
                _ => panic!("case {i} at line {line}: {got:?}, wanted {want:?}"),
            }
        }
        // time going back between line k and the next
        let mut v = lines.clone();
        v.swap(k, k + 1);
        let e = same_both_ways(join(&v).as_bytes()).expect("an error");
        assert!(
            e.contains(&format!("line {}, column `time_s`", line + 1)),
            "{e}"
        );
    }
    // a gap of 20 samples right at the cut: the error names the row after it
    let gap: Vec<String> = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| !(cut..cut + 20).contains(i))
        .map(|(_, l)| l.clone())
        .collect();
    let e = same_both_ways(join(&gap).as_bytes()).expect("an error");
    assert!(
        e.contains(&format!("line {}, column `time_s`", cut + 1)),
        "{e}"
    );
}

#[test]
fn the_binary_reports_the_same_on_one_thread_and_two() {
    let (dir, path, text) = sim_csv("cli");
    let (lines, cut) = lines_and_cut(&text);
    let bad: Vec<String> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| match i {
            i if i == cut + 3 => l.replacen(',', ",oops", 1),
            _ => l.clone(),
        })
        .collect();
    let bad_path = dir.join("bad.csv");
    std::fs::write(&bad_path, bad.join("\n") + "\n").unwrap();
    let crlf_path = dir.join("crlf.csv");
    std::fs::write(&crlf_path, text.replace('\n', "\r\n")).unwrap();
    for p in [&path, &bad_path, &crlf_path] {
        let one = inspect(p, "1");
        assert_eq!(one, inspect(p, "2"), "{}", p.display());
        let ok = p != &bad_path;
        assert_eq!(
            one.0,
            Some(if ok { 0 } else { 1 }),
            "{}",
            common::text(&one.2)
        );
    }
    let e = common::text(&inspect(&bad_path, "2").2);
    assert!(e.contains(&format!("line {}", cut + 4)), "{e}");
}
