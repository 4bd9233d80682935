//! The plain case of a canonical CSV body, parsed in parallel: ASCII fields separated by `,`,
//! rows ended by `\n` or `\r\n`, `#` comment lines and empty lines, numbers in the decimal form
//! `[+-]digits[.digits][e[+-]digits]`, every value finite, at most `MAX_MAGNITUDE` and time
//! increasing. The body is split at line boundaries into one piece per thread share and each
//! piece parsed on its own. Anything outside the plain case (a quote, a non-ASCII byte, a short
//! row, a field that is not such a number, a value the checks refuse) gives `None`, and the
//! caller reads the file by the general path, which finds the first problem and names its line
//! and column; so this path never decides an error and returns exactly what the general path
//! returns for the files it accepts (the same values: a decimal number is converted exactly as
//! `str::parse::<f64>` does, correctly rounded).

use std::mem::MaybeUninit;

use super::MAX_MAGNITUDE;
use crate::signals::Channel;

/// Slots: time, then every channel.
const SLOTS: usize = Channel::COUNT + 1;

/// Slot of a field that is not read.
const SKIP: u8 = u8::MAX;

/// The rows of a body: time and the channels (empty where the file has no column). The line
/// of a row, wanted only for a message, is found again by [`line_of_row`].
pub(super) struct Rows {
    pub(super) time_s: Vec<f64>,
    pub(super) data: [Vec<f64>; Channel::COUNT],
}

/// One piece's part of each whole column (empty for a column the file does not have), written
/// front to back.
type Part<'a> = [&'a mut [MaybeUninit<f64>]; SLOTS];

/// Parses `body` (what follows the header line) with the file's column `c` read into slot `s`
/// for each `(s, c)` of `pos` (slot 0 time, 1.. the channels) and rows of at least `width`
/// fields. `None` outside the plain case (see the module doc).
///
/// The rows of each piece are counted first ([`rows_in`]), so that every piece writes its values
/// straight into its own stretch of the whole columns: each column is allocated once and
/// touched once, with no growth and no copy of a piece's columns into the whole.
pub(super) fn parse(body: &[u8], pos: &[(usize, usize)], width: usize) -> Option<Rows> {
    let mut slots = vec![SKIP; width];
    for &(s, c) in pos {
        *slots.get_mut(c)? = u8::try_from(s).ok().filter(|&s| usize::from(s) < SLOTS)?;
    }
    let present: Vec<usize> = pos.iter().map(|p| p.0).collect();
    // one piece per thread (`parallel::map` gives each thread one contiguous run of pieces,
    // so more pieces would only add edges)
    let pieces = split(body, crate::parallel::threads());
    let counts = crate::parallel::map(&pieces, |p| rows_in(p));
    let total: usize = counts.iter().sum();
    let mut cols: [Vec<f64>; SLOTS] = std::array::from_fn(|_| Vec::new());
    for &s in &present {
        cols.get_mut(s)?.try_reserve_exact(total).ok()?;
    }
    let mut parts: Vec<Part<'_>> = counts
        .iter()
        .map(|_| std::array::from_fn(|_| Default::default()))
        .collect();
    for (s, c) in cols.iter_mut().enumerate() {
        if !present.contains(&s) {
            continue;
        }
        let mut rest = c.spare_capacity_mut();
        for (part, &n) in parts.iter_mut().zip(&counts) {
            let (a, b) = std::mem::take(&mut rest).split_at_mut_checked(n)?;
            *part.get_mut(s)? = a;
            rest = b;
        }
    }
    let jobs: Vec<std::sync::Mutex<(&[u8], Part<'_>)>> = pieces
        .iter()
        .zip(parts)
        .map(|(&b, part)| std::sync::Mutex::new((b, part)))
        .collect();
    let done = crate::parallel::map(&jobs, |job| {
        let mut job = job.lock().ok()?;
        let (b, part) = &mut *job;
        piece(b, part, &slots, &present, width)
    });
    done.into_iter().collect::<Option<Vec<()>>>()?;
    drop(jobs);
    for &s in &present {
        let c = cols.get_mut(s)?;
        // SAFETY: `c` has room for `total` values (reserved above), and its first `total` were
        // all written: the parts tile them (piece by piece, `counts` long each, summing to
        // `total`), and every piece returned `Some`, which `piece` gives only after writing every
        // value of each of its present parts.
        unsafe { c.set_len(total) };
    }
    let [time_s, data @ ..] = cols;
    // time increases across the pieces' edges too
    let mut edge = 0usize;
    for &n in counts.iter().take(counts.len().saturating_sub(1)) {
        edge += n;
        let prev = edge.checked_sub(1).and_then(|i| time_s.get(i));
        if let (Some(&prev), Some(&next)) = (prev, time_s.get(edge)) {
            if next <= prev {
                return None;
            }
        }
    }
    Some(Rows { time_s, data })
}

/// The rows [`piece`] reads from `b` when it accepts it: the lines that are neither empty nor a
/// comment, i.e. the line starts (at 0 and after each `\n`) whose byte is neither `\n` nor `#`.
/// Counted 255 bytes at a time into one byte, which the compiler makes vector instructions.
fn rows_in(b: &[u8]) -> usize {
    let row = |c: u8| (c != b'\n') & (c != b'#');
    let first = usize::from(b.first().is_some_and(|&c| row(c)));
    let (Some(a), Some(c)) = (b.get(..b.len().saturating_sub(1)), b.get(1..)) else {
        return first;
    };
    a.chunks(255).zip(c.chunks(255)).fold(first, |n, (x, y)| {
        let s = x.iter().zip(y).fold(0u8, |s, (&p, &q)| {
            s.wrapping_add(u8::from((p == b'\n') & row(q)))
        });
        n + usize::from(s)
    })
}

/// The line of row `row` (0-based, data rows only) of a body [`parse`] accepted whose first
/// line is line `first_line`: every line of such a body is empty, a comment or a row.
pub(super) fn line_of_row(body: &[u8], first_line: u64, row: usize) -> u64 {
    let mut rows = body
        .split(|&b| b == b'\n')
        .enumerate()
        .filter(|(_, l)| !matches!(l.first(), None | Some(b'#')));
    rows.nth(row)
        .map_or(first_line, |(n, _)| first_line + n as u64)
}

/// `body` cut into about `n` pieces, each ending just after a `\n` (the last at the end).
fn split(body: &[u8], n: usize) -> Vec<&[u8]> {
    let size = body.len().div_ceil(n.max(1)).max(1 << 16);
    let mut out = Vec::new();
    let mut rest = body;
    while !rest.is_empty() {
        let cut = if rest.len() <= size {
            rest.len()
        } else {
            rest[size..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(rest.len(), |i| size + i + 1)
        };
        let (a, b) = rest.split_at(cut);
        out.push(a);
        rest = b;
    }
    out
}

/// The rows of one piece written into `out`, its part of each column; `None` outside the plain
/// case. Each value goes to its column as it is read (a row that turns out wrong makes the whole
/// piece `None`, and then no column is used); `Some` only when every present part is filled,
/// one value per row.
fn piece(
    b: &[u8],
    out: &mut Part<'_>,
    slots: &[u8],
    present: &[usize],
    width: usize,
) -> Option<()> {
    // the next value's index in each part
    let mut at = [0usize; SLOTS];
    let mut k = 0usize;
    let mut prev_t = f64::NEG_INFINITY;
    while let Some(&c) = b.get(k) {
        match c {
            b'\n' => {
                k += 1;
                continue;
            }
            b'#' => {
                k += comment(b.get(k..)?)?;
                continue;
            }
            _ => {}
        }
        let mut field = 0usize;
        loop {
            k += blanks(b, k);
            let rest = b.get(k..)?;
            match slots.get(field) {
                Some(&s) if s != SKIP => {
                    let (v, len) = number(rest)?;
                    if v.abs() > MAX_MAGNITUDE {
                        return None;
                    }
                    if s == 0 {
                        // time increases
                        if v <= prev_t {
                            return None;
                        }
                        prev_t = v;
                    }
                    let s = usize::from(s);
                    let i = at.get_mut(s)?;
                    *out.get_mut(s)?.get_mut(*i)? = MaybeUninit::new(v);
                    *i += 1;
                    k += len;
                }
                _ => k += other(rest)?,
            }
            k += blanks(b, k);
            field += 1;
            match b.get(k) {
                Some(b',') => k += 1,
                Some(b'\n') => {
                    k += 1;
                    break;
                }
                Some(b'\r') if b.get(k + 1) == Some(&b'\n') => {
                    k += 2;
                    break;
                }
                None => break,
                Some(_) => return None,
            }
        }
        if field < width {
            return None;
        }
    }
    present
        .iter()
        .all(|&s| {
            at.get(s)
                .is_some_and(|&n| out.get(s).is_some_and(|p| p.len() == n))
        })
        .then_some(())
}

/// Length of a comment line with its `\n` (ASCII, no lone `\r`).
fn comment(b: &[u8]) -> Option<usize> {
    let end = b.iter().position(|&c| c == b'\n').unwrap_or(b.len());
    let text = &b[..end];
    let lone_cr = text
        .iter()
        .enumerate()
        .any(|(i, &c)| c == b'\r' && i + 1 != text.len());
    if lone_cr || !text.is_ascii() {
        return None;
    }
    Some((end + 1).min(b.len()))
}

/// Spaces and tabs in `b` from `k` (none, in the common case, is one test).
#[inline(always)]
fn blanks(b: &[u8], k: usize) -> usize {
    match b.get(k) {
        Some(b' ' | b'\t') => b
            .iter()
            .skip(k)
            .take_while(|&&c| c == b' ' || c == b'\t')
            .count(),
        _ => 0,
    }
}

/// Length of a field that is not read: up to the next `,` or line end; printable ASCII only,
/// no quote.
fn other(b: &[u8]) -> Option<usize> {
    let n = b
        .iter()
        .take_while(|&&c| c != b',' && c != b'\n' && c != b'\r')
        .count();
    let plain = b[..n]
        .iter()
        .all(|&c| (c == b'\t' || (b' '..=b'~').contains(&c)) && c != b'"');
    plain.then_some(n)
}

/// The decimal digit at `b[i]`, if there is one.
#[inline(always)]
fn digit(b: &[u8], i: usize) -> Option<u64> {
    b.get(i)
        .map(|c| c.wrapping_sub(b'0'))
        .filter(|&d| d < 10)
        .map(u64::from)
}

/// The eight bytes of `b` from `i` as one integer when all eight are decimal digits.
#[inline(always)]
fn eight(b: &[u8], i: usize) -> Option<u64> {
    let chunk: [u8; 8] = b.get(i..i.checked_add(8)?)?.try_into().ok()?;
    let v = u64::from_le_bytes(chunk);
    // all eight bytes in b'0'..=b'9'
    let low = v.wrapping_sub(0x3030_3030_3030_3030);
    let high = v.wrapping_add(0x4646_4646_4646_4646);
    if (low | high) & 0x8080_8080_8080_8080 != 0 {
        return None;
    }
    // pairs, then fours, then all eight (most significant digit first in memory)
    let v = low.wrapping_mul(10).wrapping_add(low >> 8) & 0x00FF_00FF_00FF_00FF;
    let v = v.wrapping_mul(100).wrapping_add(v >> 16) & 0x0000_FFFF_0000_FFFF;
    Some(v.wrapping_mul(10_000).wrapping_add(v >> 32) & 0xFFFF_FFFF)
}

/// The digits' integer of a number being read, and whether it passed 2^64 (then only
/// `str::parse` can convert the text).
struct Mantissa {
    m: u64,
    over: bool,
}

impl Mantissa {
    /// `m · scale + v`, noting an overflow.
    #[inline(always)]
    fn push(&mut self, scale: u64, v: u64) {
        let (x, o1) = self.m.overflowing_mul(scale);
        let (y, o2) = x.overflowing_add(v);
        self.m = y;
        self.over |= o1 | o2;
    }
}

/// Appends the decimal digits of `b` from `i` to `mant` (eight at a time where it can); returns
/// how many there were.
#[inline(always)]
fn digits_into(b: &[u8], i: usize, mant: &mut Mantissa) -> usize {
    let mut j = i;
    while let Some(v) = eight(b, j) {
        mant.push(100_000_000, v);
        j += 8;
    }
    while let Some(d) = digit(b, j) {
        mant.push(10, d);
        j += 1;
    }
    j - i
}

/// Exact powers of ten 10^0..=10^22 (each a double).
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// 10^0..=10^38, every power of ten a `u128` holds.
const POW10_U128: [u128; 39] = {
    let mut t = [1u128; 39];
    let mut i = 1;
    while i < 39 {
        t[i] = t[i - 1] * 10;
        i += 1;
    }
    t
};

/// `m · 10^exp` correctly rounded (as `str::parse` rounds: to nearest, ties to even) by exact
/// integer arithmetic, for the digits' integers Clinger's path cannot take (above 2^53): a
/// product that fits a `u128` is converted by the cast, which rounds correctly; a quotient by
/// 10^k (k ≤ 21, so that the shifted dividend fits) is taken with at least 55 bits, and a
/// nonzero remainder sets its lowest bit ("round to odd": with two bits or more below the 53
/// kept, that bit stands for every part below it), so the cast rounds it as the exact quotient.
/// None outside these cases (the caller falls back on `str::parse`).
fn exact(m: u64, exp: i64) -> Option<f64> {
    if m == 0 {
        return Some(0.0);
    }
    if exp >= 0 {
        let p = u128::from(m).checked_mul(*POW10_U128.get(usize::try_from(exp).ok()?)?)?;
        return Some(p as f64);
    }
    let k = usize::try_from(exp.unsigned_abs())
        .ok()
        .filter(|&k| k <= 21)?;
    let d = POW10_U128[k];
    let d_bits = 128 - d.leading_zeros();
    let m_bits = 64 - m.leading_zeros();
    // the quotient's bits: at least 55 (the dividend has 55 more bits than the divisor)
    let shift = (55 + d_bits).saturating_sub(m_bits);
    let n = u128::from(m) << shift;
    // one division: the remainder from the quotient (q·d ≤ n)
    let q = n / d;
    let r = n - q * d;
    // below 2^64 (below 2^56 when shifted), so the cheaper u64 cast, which rounds alike
    let q = u64::try_from(q | u128::from(r != 0)).ok()?;
    // 2^-shift, exact (shift is at most 55 + 70 - 54)
    let scale = f64::from_bits(u64::from(1023 - shift) << 52);
    Some(q as f64 * scale)
}

/// A decimal number at the start of `b` and its length: `[+-](d+[.d*]|.d+)[(e|E)[+-]d+]`.
/// With at most 2^53 as the digits' integer and a power of ten within ±22, both operands are
/// exact and the one product or quotient is the correctly rounded value (Clinger's fast path);
/// otherwise the text goes to `str::parse`. Either way the value is `str::parse`'s.
#[inline(always)]
fn number(b: &[u8]) -> Option<(f64, usize)> {
    let sign = b.first().copied();
    let mut i = usize::from(matches!(sign, Some(b'+' | b'-')));
    // the digits as one integer, and the power of ten
    let mut mant = Mantissa { m: 0, over: false };
    let int = digits_into(b, i, &mut mant);
    i += int;
    let mut exp = 0i64;
    let mut frac = 0;
    if b.get(i) == Some(&b'.') {
        i += 1;
        frac = digits_into(b, i, &mut mant);
        i += frac;
        exp = -(frac as i64);
    }
    if int + frac == 0 {
        return None;
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        let (e, len) = exponent(b.get(i + 1..)?)?;
        exp += e;
        i += 1 + len;
    }
    let m = mant.m;
    let fast = match POW10.get(exp.unsigned_abs() as usize) {
        _ if mant.over => None,
        Some(&p) if m <= 1 << 53 => {
            let m = m as f64;
            Some(if exp < 0 { m / p } else { m * p })
        }
        _ => exact(m, exp),
    };
    if let Some(v) = fast {
        return Some((if sign == Some(b'-') { -v } else { v }, i));
    }
    let v: f64 = std::str::from_utf8(b.get(..i)?).ok()?.parse().ok()?;
    v.is_finite().then_some((v, i))
}

/// The exponent after an `e`: `[+-]digits` (held at ±100,000, far past any finite double's),
/// and its length; None without digits.
fn exponent(b: &[u8]) -> Option<(i64, usize)> {
    let negative = b.first() == Some(&b'-');
    let mut j = usize::from(matches!(b.first(), Some(b'+' | b'-')));
    let first = j;
    let mut e = 0i64;
    while let Some(d) = b.get(j).map(|c| c.wrapping_sub(b'0')).filter(|&d| d < 10) {
        e = (e * 10 + i64::from(d)).min(100_000);
        j += 1;
    }
    (j > first).then_some((if negative { -e } else { e }, j))
}

#[cfg(test)]
mod tests {
    use super::{number, rows_in};

    /// The lines of `b` that are neither empty nor a comment, by splitting it into lines.
    fn rows_by_lines(b: &[u8]) -> usize {
        let mut lines: Vec<&[u8]> = b.split(|&c| c == b'\n').collect();
        if b.last() == Some(&b'\n') || b.is_empty() {
            lines.pop(); // what follows the last line end is no line
        }
        lines
            .iter()
            .filter(|l| !matches!(l.first(), None | Some(b'#')))
            .count()
    }

    #[test]
    fn the_row_count_is_that_of_the_lines_split() {
        let mut cases: Vec<Vec<u8>> = [
            "",
            "\n",
            "\n\n",
            "#",
            "#\n",
            "1",
            "1\n",
            "1,2\n3,4",
            "1\r\n2\r\n",
            "\r\n",
            "# a\n\n1,2\n#x\n\n3\n",
            "a#\n#b\n\n\nc\n",
        ]
        .iter()
        .map(|s| s.as_bytes().to_vec())
        .collect();
        // long bodies, past the 255-byte blocks: every mix of the three line kinds
        let mut x = 7u64;
        for n in [254usize, 255, 256, 511, 5000] {
            let mut b = Vec::new();
            while b.len() < n {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                b.extend_from_slice(match x >> 62 {
                    0 => &b"\n"[..],
                    1 => b"# note, 1\n",
                    _ => b"0.25,-3e2,17\n",
                });
            }
            cases.push(b.clone());
            b.pop();
            cases.push(b);
        }
        for b in &cases {
            assert_eq!(
                rows_in(b),
                rows_by_lines(b),
                "{:?}",
                String::from_utf8_lossy(b)
            );
        }
    }

    #[test]
    fn numbers_are_those_of_str_parse() {
        let cases = [
            "0",
            "-0",
            "+1",
            "1.",
            ".5",
            "-.5",
            "10",
            "10.004",
            "0.0007560223684054951",
            "-0.00006938442488565869",
            "1e5",
            "1E-5",
            "2.5e+3",
            "123456789012345678901234",
            "9007199254740993",
            "0.1",
            "0.30000000000000004",
            "1e22",
            "1e23",
            "4.9e-324",
            "1.7976931348623157e308",
            "00012.50",
            "3.14159265358979323846",
        ];
        for c in cases {
            let want: f64 = c.parse().unwrap();
            let (got, len) = number(c.as_bytes()).unwrap();
            assert_eq!(len, c.len(), "{c}");
            assert_eq!(got.to_bits(), want.to_bits(), "{c}");
        }
        for c in ["", "-", ".", "e5", "inf", "NaN", "+.e1"] {
            assert!(number(c.as_bytes()).is_none(), "{c}");
        }
        // the exact path on every kind of digits it takes, against str::parse: shortest
        // round-trip forms, 17 and 19-20 significant digits, exact ties between two doubles
        let mut rng = crate::sim::Rng::new(11);
        let mut texts = Vec::new();
        for _ in 0..40_000 {
            let mag = 10f64.powf(rng.uniform() * 30.0 - 22.0);
            let v = (rng.uniform() - 0.5) * mag;
            texts.push(format!("{v}"));
            texts.push(format!("{v:.17e}"));
            texts.push(format!("{v:.19}"));
            texts.push(format!("{:.20}", v.abs()));
        }
        for k in 0..8u32 {
            for j in [1u64, 3, 5, 7, 12_345, 99_999] {
                // (2^53 + odd) / 2^k: halfway between two doubles, written as T·5^k / 10^k
                let t = (1u64 << 53) + 2 * j + 1;
                if let Some(n) = u128::from(t).checked_mul(5u128.pow(k)) {
                    texts.push(format!("{n}e-{k}"));
                    texts.push(format!("{}e-{k}", n + 1));
                    texts.push(format!("{}e-{k}", n - 1));
                }
            }
        }
        for c in &texts {
            let want: f64 = c.parse().unwrap();
            let (got, len) = number(c.as_bytes()).unwrap();
            assert_eq!(len, c.len(), "{c}");
            assert_eq!(got.to_bits(), want.to_bits(), "{c}");
        }
        // stops at what is not part of the number; an exponent needs digits
        assert_eq!(number(b"1.5,2").unwrap().1, 3);
        assert!(number(b"1e").is_none());
        assert!(number(b"1e+").is_none());
    }
}
