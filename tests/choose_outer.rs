//! The choice's shared outer fits (each outer model's moments and QR once, per candidate only
//! Σ y ζᵀ and the residual moments) against the outer fit built from the candidate's own blocks
//! (`Prepared::outer`): the same K_P^O to rounding, the same equation count and condition number,
//! every outer model of the default grid, MIMO and SISO, each initial condition; and all outer
//! models of a candidate in one pass the same as one at a time.

use vrft::predict::Grid;
use vrft::signals::Signals;
use vrft::sim::{simulate, Experiment, Vehicle};
use vrft::vrft::cascade::{Initial, Mode, OuterFit, Prepared};
use vrft::vrft::{ControllerClass, Gains, ReferenceModel, TuneOptions};

fn flight() -> Signals {
    simulate(
        &Vehicle::default(),
        &Gains::baseline(),
        &Experiment::prbs(),
        3,
    )
    .unwrap()
}

fn gains(o: &OuterFit) -> [f64; 4] {
    let k = o.p.as_ref().expect("outer loop defined");
    [k[(0, 0)], k[(0, 1)], k[(1, 0)], k[(1, 1)]]
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-300)
}

#[test]
fn shared_outer_fits_are_the_outer_fit_of_each_candidate() {
    let s = flight();
    for (mode, initial) in [
        (Mode::Mimo, Initial::Steady),
        (Mode::Siso, Initial::Steady),
        (Mode::Mimo, Initial::Zero),
    ] {
        let opts = TuneOptions {
            mode,
            initial,
            ..TuneOptions::default()
        };
        let prepared = Prepared::new(&s, &opts).unwrap();
        let grid = Grid::default();
        let models: Vec<ReferenceModel> = grid
            .outer
            .iter()
            .map(|o| ReferenceModel::second_order(o.0, o.1, o.2, s.ts).unwrap())
            .collect();
        let parts: Vec<_> = models.iter().map(|mo| prepared.outer_parts(mo)).collect();
        let refs: Vec<_> = parts.iter().collect();
        let mut compared = 0;
        for spec in [(20.0, 0.7, 0), (50.0, 0.7, 1), (80.0, 1.0, 1)] {
            let mi = ReferenceModel::second_order(spec.0, spec.1, spec.2, s.ts).unwrap();
            let inner = prepared.inner_all(&mi).unwrap();
            let ri = prepared.rate_setpoint(&inner).unwrap();
            let many = prepared.outer_with_many(&ri, &refs);
            for ((mo, p), together) in models.iter().zip(&parts).zip(many) {
                let exact = prepared.outer(&ri, mo).unwrap();
                let shared = prepared.outer_with(&ri, p).unwrap();
                let together = together.unwrap();
                // one pass for every outer model sums exactly what one model's pass sums
                assert_eq!(gains(&shared), gains(&together), "{mode:?} {initial:?}");
                for (a, b) in gains(&exact).iter().zip(gains(&shared)) {
                    assert!(
                        close(*a, b, 1e-12),
                        "{mode:?} {initial:?} {spec:?}: {a} {b}"
                    );
                }
                for (e, f) in exact.loops.iter().zip(&shared.loops) {
                    assert_eq!(e.equations, f.equations);
                    assert_eq!(e.condition, f.condition, "R and its QR are the same");
                    assert!(close(e.residual_rms, f.residual_rms, 1e-9));
                }
                assert_eq!(exact.loops.len(), shared.loops.len());
                compared += 1;
            }
        }
        assert_eq!(compared, 3 * grid.outer.len());
    }
}

/// Several virtual rate set-points in one pass over the shared columns (three: a pass of two
/// and one of one in MIMO, one of three in SISO) give each set-point's fits of its own pass,
/// bit for bit.
#[test]
fn set_points_fitted_together_are_each_fitted_alone() {
    let s = flight();
    let cases = [
        TuneOptions::default(),
        TuneOptions {
            mode: Mode::Siso,
            ..TuneOptions::default()
        },
        TuneOptions {
            controller: ControllerClass::Ardupilot,
            ..TuneOptions::default()
        },
    ];
    for opts in cases {
        let mode = opts.mode;
        let prepared = Prepared::new(&s, &opts).unwrap();
        let parts: Vec<_> = Grid::default()
            .outer
            .iter()
            .map(|o| ReferenceModel::second_order(o.0, o.1, o.2, s.ts).unwrap())
            .map(|mo| prepared.outer_parts(&mo))
            .collect();
        let refs: Vec<_> = parts.iter().collect();
        let ris: Vec<[Vec<f64>; 2]> = [(20.0, 0.7, 0), (50.0, 0.7, 1), (80.0, 1.0, 1)]
            .iter()
            .map(|spec| {
                let mi = ReferenceModel::second_order(spec.0, spec.1, spec.2, s.ts).unwrap();
                prepared
                    .rate_setpoint(&prepared.inner_all(&mi).unwrap())
                    .unwrap()
            })
            .collect();
        // the set-points two to a pass are those of one at a time
        let fits: Vec<_> = [(20.0, 0.7, 0), (50.0, 0.7, 1), (80.0, 1.0, 1)]
            .iter()
            .map(|spec| {
                let mi = ReferenceModel::second_order(spec.0, spec.1, spec.2, s.ts).unwrap();
                prepared.inner_all(&mi).unwrap()
            })
            .collect();
        let paired = prepared.rate_setpoints(&fits.iter().collect::<Vec<_>>());
        assert_eq!(paired.len(), 3);
        for (p, ri) in paired.iter().zip(&ris) {
            assert_eq!(p.as_ref().unwrap(), ri, "{mode:?}");
        }
        let together = prepared.outer_with_many_on(&ris.iter().collect::<Vec<_>>(), &refs);
        assert_eq!(together.len(), ris.len());
        for (ri, got) in ris.iter().zip(together) {
            let alone = prepared.outer_with_many(ri, &refs);
            assert_eq!(got.len(), refs.len());
            for (a, b) in alone.iter().zip(&got) {
                let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
                assert_eq!(
                    gains(a).map(f64::to_bits),
                    gains(b).map(f64::to_bits),
                    "{mode:?}"
                );
                assert_eq!(a.loops.len(), b.loops.len());
                for (x, y) in a.loops.iter().zip(&b.loops) {
                    assert_eq!(x.residual_rms.to_bits(), y.residual_rms.to_bits());
                    assert_eq!((x.equations, x.condition), (y.equations, y.condition));
                }
            }
        }
    }
}
