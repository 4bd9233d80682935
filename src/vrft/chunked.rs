//! The two inner loops of the choice's shared outer fits ([`super::targets`]): several
//! reference models applied to the same signals chunk by chunk, four recursions to an AVX
//! register where the processor has AVX2 (the same arithmetic as
//! [`super::reference::ReferenceModel::filter_many`], operation for operation, so the same
//! numbers), and the sums of products of one or two signals with a few others over a chunk
//! (fused multiply-adds, four partial sums per product).

use super::reference::ReferenceModel;

/// Samples filtered and summed at a time (a chunk of every output and column stays in L1/L2).
pub(super) const CHUNK: usize = 512;

/// Largest reference-model order the chunked filter takes (M_o of the grid: 2 plus its delay).
pub(super) const MAX_ORDER: usize = 6;

/// Each of `models` (all of order `order`, 1..=[`MAX_ORDER`]) applied to each of `xs` (all of
/// one length), the outputs side by side (model j's of x a at j·xs.len() + a), handed to
/// `each` chunk by chunk with the chunk's first sample. `steady`: every sample before the
/// first taken as the first (else 0), as [`ReferenceModel::filter_many`].
pub(super) fn filtered(
    models: &[&ReferenceModel],
    order: usize,
    xs: &[&[f64]],
    steady: bool,
    each: &mut dyn FnMut(usize, &[&[f64]]),
) {
    match order {
        1 => chunked::<1>(models, xs, steady, each),
        2 => chunked::<2>(models, xs, steady, each),
        3 => chunked::<3>(models, xs, steady, each),
        4 => chunked::<4>(models, xs, steady, each),
        5 => chunked::<5>(models, xs, steady, each),
        _ => chunked::<MAX_ORDER>(models, xs, steady, each),
    }
}

/// One recursion: its coefficients (descending powers of z, zero beyond N), state and input.
#[derive(Clone, Copy)]
struct Chain<const N: usize> {
    b: [f64; 8],
    a: [f64; 8],
    st: [f64; N],
    x: usize,
}

impl<const N: usize> Chain<N> {
    /// The recursion of `mo` on input `x` (of `xs`), in the state of an input constant at its
    /// value before the window forever before (as `ReferenceModel`'s).
    fn new(mo: &ReferenceModel, x: usize, xs: &[&[f64]], steady: bool) -> Chain<N> {
        let (num, den) = mo.coefficients();
        let mut c = Chain {
            b: [0.0; 8],
            a: [0.0; 8],
            st: [0.0; N],
            x,
        };
        c.b[..=N].copy_from_slice(&num[..=N]);
        c.a[..=N].copy_from_slice(&den[..=N]);
        let xb = if steady {
            xs[x].first().copied().unwrap_or(0.0)
        } else {
            0.0
        };
        let yb = mo.output_before(xb);
        c.st = std::array::from_fn(|i| (i + 1..=N).map(|j| num[j] * xb - den[j] * yb).sum());
        c
    }

    /// One step of the transposed direct-form II recursion.
    #[inline(always)]
    fn step(&mut self, x: f64) -> f64 {
        let (b, a, st) = (&self.b, &self.a, &mut self.st);
        let y = b[0] * x + st[0];
        for i in 0..N - 1 {
            st[i] = st[i + 1] + b[i + 1] * x - a[i + 1] * y;
        }
        st[N - 1] = b[N] * x - a[N] * y;
        y
    }
}

/// The transposed direct-form II filter of order N of each model on each of `xs`, in chunks of
/// [`CHUNK`] samples: four recursions at a time in AVX registers where the processor has AVX2
/// and each group of four reads the same inputs (one or two signals), else one at a time.
fn chunked<const N: usize>(
    models: &[&ReferenceModel],
    xs: &[&[f64]],
    steady: bool,
    each: &mut dyn FnMut(usize, &[&[f64]]),
) {
    let m = xs.len();
    let mut chains: Vec<Chain<N>> = Vec::new();
    for mo in models {
        for k in 0..m {
            chains.push(Chain::new(mo, k, xs, steady));
        }
    }
    let real = chains.len();
    let len = xs.first().map_or(0, |x| x.len());
    #[cfg(target_arch = "x86_64")]
    {
        if m > 0 && 4 % m == 0 && std::arch::is_x86_feature_detected!("avx2") {
            // pad to whole groups of four with recursions that hold 0 (their outputs unused)
            while chains.len() % 4 != 0 {
                let x = chains.len() % m;
                chains.push(Chain {
                    b: [0.0; 8],
                    a: [0.0; 8],
                    st: [0.0; N],
                    x,
                });
            }
            let mut groups: Vec<Group<N>> = chains.chunks(4).map(Group::of).collect();
            let mut bufs = vec![vec![0.0f64; CHUNK]; chains.len()];
            let mut xin = vec![[0.0f64; 4]; CHUNK];
            let mut t0 = 0;
            while t0 < len {
                let l = CHUNK.min(len - t0);
                for (r, v) in xin[..l].iter_mut().enumerate() {
                    *v = std::array::from_fn(|s| xs[s % m][t0 + r]);
                }
                for (gs, outs) in groups.chunks_mut(4).zip(bufs.chunks_mut(16)) {
                    // SAFETY: the processor has AVX2 (checked above); every buffer holds CHUNK
                    // ≥ l samples and `outs` four per group.
                    unsafe { filter_groups(gs, &xin[..l], outs) };
                }
                let views: Vec<&[f64]> = bufs[..real].iter().map(|o| &o[..l]).collect();
                each(t0, &views);
                t0 += l;
            }
            return;
        }
    }
    let mut bufs = vec![vec![0.0f64; CHUNK]; real];
    let mut t0 = 0;
    while t0 < len {
        let l = CHUNK.min(len - t0);
        for r in 0..l {
            for (c, o) in chains.iter_mut().zip(bufs.iter_mut()) {
                o[r] = c.step(xs[c.x][t0 + r]);
            }
        }
        let views: Vec<&[f64]> = bufs.iter().map(|o| &o[..l]).collect();
        each(t0, &views);
        t0 += l;
    }
}

/// Four recursions side by side: coefficient i of each in `b[i]`, `a[i]`, state j in `st[j]`.
#[derive(Clone, Copy)]
struct Group<const N: usize> {
    b: [[f64; 4]; 8],
    a: [[f64; 4]; 8],
    st: [[f64; 4]; N],
}

impl<const N: usize> Group<N> {
    fn of(c: &[Chain<N>]) -> Group<N> {
        Group {
            b: std::array::from_fn(|i| std::array::from_fn(|s| c[s].b[i])),
            a: std::array::from_fn(|i| std::array::from_fn(|s| c[s].a[i])),
            st: std::array::from_fn(|j| std::array::from_fn(|s| c[s].st[j])),
        }
    }
}

/// The groups `gs` (one to four) over the inputs `xin` (sample r of the four recursions of a
/// group in `xin[r]`), group g's outputs into `outs[4g..4g + 4]`, the groups' steps
/// interleaved; each step as [`Chain::step`] (multiplies, adds and subtracts, no fused
/// operation), so the outputs are those of the scalar recursion bit for bit.
///
/// # Safety
/// The processor has AVX2; `outs` holds 4·gs.len() buffers of at least xin.len() samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn filter_groups<const N: usize>(
    gs: &mut [Group<N>],
    xin: &[[f64; 4]],
    outs: &mut [Vec<f64>],
) {
    match gs.len() {
        4 => unsafe { filter_batch::<N, 4>(gs, xin, outs) },
        3 => unsafe { filter_batch::<N, 3>(gs, xin, outs) },
        2 => unsafe { filter_batch::<N, 2>(gs, xin, outs) },
        _ => unsafe { filter_batch::<N, 1>(gs, xin, outs) },
    }
}

/// [`filter_groups`] of exactly G groups.
///
/// # Safety
/// As [`filter_groups`], with gs.len() == G.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
unsafe fn filter_batch<const N: usize, const G: usize>(
    gs: &mut [Group<N>],
    xin: &[[f64; 4]],
    outs: &mut [Vec<f64>],
) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_permute2f128_pd,
        _mm256_storeu_pd, _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
    };
    assert!(gs.len() == G && outs.len() >= 4 * G && outs.iter().all(|o| o.len() >= xin.len()));
    let l = xin.len();
    // SAFETY (every load and store): the arrays hold four doubles, the buffers l ≥ r + 4
    let ld = |p: &[f64; 4]| unsafe { _mm256_loadu_pd(p.as_ptr()) };
    let mut st: [[__m256d; N]; G] =
        std::array::from_fn(|g| std::array::from_fn(|j| ld(&gs[g].st[j])));
    let b: [[__m256d; 8]; G] = std::array::from_fn(|g| std::array::from_fn(|i| ld(&gs[g].b[i])));
    let a: [[__m256d; 8]; G] = std::array::from_fn(|g| std::array::from_fn(|i| ld(&gs[g].a[i])));
    let step = |st: &mut [__m256d; N], b: &[__m256d; 8], a: &[__m256d; 8], x: __m256d| {
        let y = _mm256_add_pd(_mm256_mul_pd(b[0], x), st[0]);
        for i in 0..N - 1 {
            let t = _mm256_add_pd(st[i + 1], _mm256_mul_pd(b[i + 1], x));
            st[i] = _mm256_sub_pd(t, _mm256_mul_pd(a[i + 1], y));
        }
        st[N - 1] = _mm256_sub_pd(_mm256_mul_pd(b[N], x), _mm256_mul_pd(a[N], y));
        y
    };
    let mut r = 0;
    while r + 4 <= l {
        let mut y: [[__m256d; 4]; G] = [[_mm256_add_pd(b[0][0], b[0][0]); 4]; G];
        for q in 0..4 {
            let x = ld(&xin[r + q]);
            for g in 0..G {
                y[g][q] = step(&mut st[g], &b[g], &a[g], x);
            }
        }
        for g in 0..G {
            // transpose: row q (sample r + q of the four recursions) to column s (recursion s)
            let t0 = _mm256_unpacklo_pd(y[g][0], y[g][1]);
            let t1 = _mm256_unpackhi_pd(y[g][0], y[g][1]);
            let t2 = _mm256_unpacklo_pd(y[g][2], y[g][3]);
            let t3 = _mm256_unpackhi_pd(y[g][2], y[g][3]);
            let cols = [
                _mm256_permute2f128_pd::<0x20>(t0, t2),
                _mm256_permute2f128_pd::<0x20>(t1, t3),
                _mm256_permute2f128_pd::<0x31>(t0, t2),
                _mm256_permute2f128_pd::<0x31>(t1, t3),
            ];
            for (s, c) in cols.iter().enumerate() {
                unsafe { _mm256_storeu_pd(outs[4 * g + s].as_mut_ptr().add(r), *c) };
            }
        }
        r += 4;
    }
    while r < l {
        let x = ld(&xin[r]);
        for g in 0..G {
            let y = step(&mut st[g], &b[g], &a[g], x);
            let mut v = [0.0f64; 4];
            unsafe { _mm256_storeu_pd(v.as_mut_ptr(), y) };
            for (s, vs) in v.iter().enumerate() {
                outs[4 * g + s][r] = *vs;
            }
        }
        r += 1;
    }
    for g in 0..G {
        for j in 0..N {
            unsafe { _mm256_storeu_pd(gs[g].st[j].as_mut_ptr(), st[g][j]) };
        }
    }
}

/// `acc[a][c] += Σ_t ys[a][t] · cols[c][t]` and `yy[a] += Σ_t ys[a][t]²` (one or two ys, the
/// ys and cols all of one length): four partial sums per product, with AVX2 fused
/// multiply-adds where the processor has them; the same sums whichever other signals are
/// passed beside.
pub(super) fn dots(ys: &[&[f64]], cols: &[&[f64]], acc: &mut [Vec<f64>], yy: &mut [f64]) {
    let len = ys.first().map_or(0, |y| y.len());
    assert!(
        (1..=2).contains(&ys.len())
            && acc.len() == ys.len()
            && yy.len() == ys.len()
            && acc.iter().all(|a| a.len() == cols.len())
            && ys.iter().chain(cols).all(|x| x.len() == len),
        "dots: shapes"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the processor has the features, and the shapes are those asserted above.
            unsafe {
                match (ys, cols.len()) {
                    ([y0, y1], 4) => dots_fma::<2, 4>([y0, y1], cols, acc, yy),
                    ([y0, y1], _) => dots_fma::<2, 0>([y0, y1], cols, acc, yy),
                    ([y0], 2) => dots_fma::<1, 2>([y0], cols, acc, yy),
                    _ => dots_fma::<1, 0>([ys[0]], cols, acc, yy),
                }
            }
            return;
        }
    }
    for ((y, acc_a), yy_a) in ys.iter().zip(acc.iter_mut()).zip(yy.iter_mut()) {
        for (col, o) in cols.iter().zip(acc_a.iter_mut()) {
            *o += dot4(y, col);
        }
        *yy_a += dot4(y, y);
    }
}

/// Σ x·w in four partial sums (t mod 4), added pairwise, then the tail.
fn dot4(x: &[f64], w: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let n4 = x.len() / 4 * 4;
    for t in (0..n4).step_by(4) {
        for l in 0..4 {
            acc[l] += x[t + l] * w[t + l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for t in n4..x.len() {
        sum += x[t] * w[t];
    }
    sum
}

/// [`dots`] with AVX2 and FMA for M ys and K columns (K = 0: any number, one column at a
/// time), each y loaded once per four samples for every column.
///
/// # Safety
/// The processor has AVX2 and FMA, and the shapes are those [`dots`] asserts.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
unsafe fn dots_fma<const M: usize, const K: usize>(
    ys: [&[f64]; M],
    cols: &[&[f64]],
    acc: &mut [Vec<f64>],
    yy: &mut [f64],
) {
    if K == 0 {
        for (c, col) in cols.iter().enumerate() {
            let (mut one, mut q) = ([[0.0]; M], [0.0; M]);
            // SAFETY: as this function's, for one column
            unsafe { dots_of::<M, 1>(ys, &[col], &mut one, &mut q) };
            for a in 0..M {
                acc[a][c] += one[a][0];
            }
        }
        let (mut none, mut q) = ([[0.0; 0]; M], [0.0; M]);
        // SAFETY: as this function's, for no column
        unsafe { dots_of::<M, 0>(ys, &[], &mut none, &mut q) };
        for a in 0..M {
            yy[a] += q[a];
        }
        return;
    }
    let cs: [&[f64]; K] = std::array::from_fn(|c| cols[c]);
    let mut out = [[0.0; K]; M];
    let mut q = [0.0; M];
    // SAFETY: as this function's
    unsafe { dots_of::<M, K>(ys, &cs, &mut out, &mut q) };
    for a in 0..M {
        for c in 0..K {
            acc[a][c] += out[a][c];
        }
        yy[a] += q[a];
    }
}

/// The sums of [`dots`] for exactly K columns, into `out` and `q`.
///
/// # Safety
/// As [`dots_fma`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
unsafe fn dots_of<const M: usize, const K: usize>(
    ys: [&[f64]; M],
    cols: &[&[f64]; K],
    out: &mut [[f64; K]; M],
    q: &mut [f64; M],
) {
    use std::arch::x86_64::{
        _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let len = ys[0].len();
    let n4 = len / 4 * 4;
    let mut s = [[_mm256_setzero_pd(); K]; M];
    let mut sq = [_mm256_setzero_pd(); M];
    let mut t = 0;
    while t < n4 {
        // SAFETY (every load): t + 4 ≤ len, the length of every y and column
        let yv: [_; M] = std::array::from_fn(|a| unsafe { _mm256_loadu_pd(ys[a].as_ptr().add(t)) });
        for c in 0..K {
            let cv = unsafe { _mm256_loadu_pd(cols[c].as_ptr().add(t)) };
            for a in 0..M {
                s[a][c] = _mm256_fmadd_pd(yv[a], cv, s[a][c]);
            }
        }
        for a in 0..M {
            sq[a] = _mm256_fmadd_pd(yv[a], yv[a], sq[a]);
        }
        t += 4;
    }
    let sum4 = |v| {
        let mut l = [0.0f64; 4];
        // SAFETY: l holds four doubles
        unsafe { _mm256_storeu_pd(l.as_mut_ptr(), v) };
        (l[0] + l[1]) + (l[2] + l[3])
    };
    for a in 0..M {
        for c in 0..K {
            let mut sum = sum4(s[a][c]);
            for tt in n4..len {
                sum = ys[a][tt].mul_add(cols[c][tt], sum);
            }
            out[a][c] = sum;
        }
        let mut sum = sum4(sq[a]);
        for tt in n4..len {
            sum = ys[a][tt].mul_add(ys[a][tt], sum);
        }
        q[a] = sum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dots_are_the_sums_of_products() {
        let y0: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin()).collect();
        let y1: Vec<f64> = (0..37).map(|i| (i as f64 * 0.11).cos()).collect();
        let cols: Vec<Vec<f64>> = (0..5)
            .map(|c| {
                (0..37)
                    .map(|i| ((i + 3 * c) as f64 * 0.7).sin() + 0.1)
                    .collect()
            })
            .collect();
        for k in 0..=5 {
            let cs: Vec<&[f64]> = cols[..k].iter().map(|c| c.as_slice()).collect();
            for ys in [vec![&y0[..], &y1[..]], vec![&y1[..]]] {
                let mut acc = vec![vec![1.0; k]; ys.len()];
                let mut yy = vec![2.0; ys.len()];
                dots(&ys, &cs, &mut acc, &mut yy);
                for (a, y) in ys.iter().enumerate() {
                    for (c, col) in cs.iter().enumerate() {
                        let e: f64 =
                            1.0 + y.iter().zip(col.iter()).map(|(u, v)| u * v).sum::<f64>();
                        assert!(
                            (acc[a][c] - e).abs() <= 1e-13 * e.abs().max(1.0),
                            "{k} {a} {c}"
                        );
                    }
                    let e: f64 = 2.0 + y.iter().map(|u| u * u).sum::<f64>();
                    assert!((yy[a] - e).abs() <= 1e-13 * e, "{k} {a}");
                }
            }
        }
    }

    #[test]
    fn the_chunked_filter_is_filter_many() {
        let ts = 0.004;
        let x0: Vec<f64> = (0..1303).map(|i| (i as f64 * 0.05).sin() + 0.3).collect();
        let x1: Vec<f64> = (0..1303).map(|i| (i as f64 * 0.013).cos()).collect();
        for (delay, omegas) in [
            (0, vec![10.0, 5.0]),
            (1, vec![7.0, 15.0, 5.0]),
            (3, vec![9.0; 5]),
        ] {
            let models: Vec<ReferenceModel> = omegas
                .iter()
                .map(|&w| ReferenceModel::second_order(w, 0.8, delay, ts).unwrap())
                .collect();
            let refs: Vec<&ReferenceModel> = models.iter().collect();
            for steady in [true, false] {
                for xs in [vec![&x0[..], &x1[..]], vec![&x1[..]]] {
                    // every model on every signal at once, model-major
                    let mut got = vec![Vec::new(); models.len() * xs.len()];
                    let mut each = |_: usize, ys: &[&[f64]]| {
                        for (g, y) in got.iter_mut().zip(ys) {
                            g.extend_from_slice(y);
                        }
                    };
                    filtered(&refs, 2 + delay, &xs, steady, &mut each);
                    let want: Vec<Vec<f64>> = models
                        .iter()
                        .flat_map(|mo| mo.filter_many(&xs, steady))
                        .collect();
                    assert_eq!(
                        got,
                        want,
                        "delay {delay}, steady {steady}, {} signals",
                        xs.len()
                    );
                }
            }
        }
    }
}
