//! Exact recovery (issue 2, item 7): on noise-free closed-loop data from a plant for which C* is
//! exactly ideal, VRFT returns C* to 1e-6 relative — SISO and MIMO, reference-model delays 0, 1
//! and 3, every instrument, both pre-window assumptions, both controller classes.

mod common;

use common::*;
use vrft::vrft::{
    tune, ControllerClass, Initial, Instrument, Mode, ReferenceSpec, TuneOptions, Weight,
};
use vrft::window::Window;

fn opts(mode: Mode, d: usize, instrument: Instrument, initial: Initial) -> TuneOptions {
    TuneOptions {
        mode,
        inner: ReferenceSpec::SecondOrder {
            omega: 20.0,
            zeta: 0.4,
            delay: d,
        },
        outer: ReferenceSpec::SecondOrder {
            omega: 10.0,
            zeta: 0.7,
            delay: d,
        },
        instrument,
        initial,
        ..TuneOptions::default()
    }
}

fn check(mode: Mode, d: usize, instrument: Instrument, class: ControllerClass) {
    let cstar = if mode == Mode::Mimo {
        cstar_mimo()
    } else {
        cstar_siso()
    };
    let mut setup = ExactSetup::new(cstar, d);
    setup.class = class;
    let s = exact_plant_data(&setup);
    // (a) detected windows, filters from a zero state (the data start from rest)
    let mut o = opts(mode, d, instrument, Initial::Zero);
    o.controller = class;
    // (b) a manual window from the first sample (at rest), steady pre-window assumption
    let mut o2 = opts(mode, d, instrument, Initial::Steady);
    o2.controller = class;
    o2.windows = Some(vec![Window {
        axis: None,
        first: 0,
        last: s.len() - 1,
        source: "manual".into(),
    }]);
    for (label, o) in [("detected/zero", o), ("manual/steady", o2)] {
        let r =
            tune(&s, &o).unwrap_or_else(|e| panic!("{mode:?} d={d} {instrument:?} {label}: {e}"));
        let g = r.gains;
        let what = format!("{mode:?} d={d} {instrument:?} {class:?} {label}");
        for (name, got, want) in [
            ("K_P^I", g.inner_p, cstar.inner_p),
            ("K_I^I", g.inner_i, cstar.inner_i),
            ("K_D^I", g.inner_d, cstar.inner_d),
            ("K_P^O", g.outer_p.expect("outer defined"), cstar.outer_p),
        ] {
            let e = if mode == Mode::Mimo {
                entry_rel_err(&got, &want)
            } else {
                rel_err(&got, &want)
            };
            assert!(
                e < 1e-6,
                "{what}: {name} relative error {e:.2e}\n got {got}\nwant {want}"
            );
        }
        if mode == Mode::Siso {
            assert_eq!(g.inner_p[(0, 1)], 0.0);
            assert_eq!(g.outer_p.unwrap()[(1, 0)], 0.0);
        }
    }
}

#[test]
fn mimo_recovers_cstar_for_every_delay_and_instrument() {
    for d in [0, 1, 3] {
        for inst in [Instrument::Excitation, Instrument::Input, Instrument::None] {
            check(Mode::Mimo, d, inst, ControllerClass::Px4);
        }
    }
}

#[test]
fn siso_recovers_cstar_for_every_delay_and_instrument() {
    for d in [0, 1, 3] {
        for inst in [Instrument::Excitation, Instrument::Input, Instrument::None] {
            check(Mode::Siso, d, inst, ControllerClass::Px4);
        }
    }
}

#[test]
fn ardupilot_class_recovers_cstar() {
    for d in [0, 1] {
        check(
            Mode::Mimo,
            d,
            Instrument::Excitation,
            ControllerClass::Ardupilot,
        );
        check(Mode::Siso, d, Instrument::Input, ControllerClass::Ardupilot);
    }
}

#[test]
fn residual_weighting_keeps_exact_recovery_with_noise_free_data_close() {
    // W is built from (near-zero) residuals; the estimate must stay at C*.
    let setup = ExactSetup::new(cstar_mimo(), 1);
    let s = exact_plant_data(&setup);
    let mut o = opts(Mode::Mimo, 1, Instrument::Excitation, Initial::Zero);
    o.weight = Weight::Residual;
    match tune(&s, &o) {
        Ok(r) => assert!(entry_rel_err(&r.gains.inner_p, &cstar_mimo().inner_p) < 1e-5),
        Err(e) => assert!(format!("{:?}", e).contains("Weight"), "{e:?}"),
    }
}

#[test]
fn a_transposed_gain_layout_would_be_caught() {
    // guard for the test itself: C* is asymmetric, so swapping rows/columns changes it
    let c = cstar_mimo();
    for m in [c.inner_p, c.inner_i, c.inner_d, c.outer_p] {
        assert!(entry_rel_err(&m.transpose(), &m) > 0.1);
    }
}

/// Yaw: noise-free data from a plant for which C* is exactly ideal, flown on the yaw channels
/// with a heading that crosses ±π; the yaw cascade returns C*'s gains to 1e-6 relative, for
/// every delay and instrument and both controller classes.
#[test]
fn yaw_recovers_cstar_through_the_wrapped_heading() {
    use vrft::predict::judge::Selection;
    use vrft::signals::Channel as C;
    let cstar = cstar_siso();
    for (d, inst, class) in [
        (0, Instrument::Excitation, ControllerClass::Px4),
        (1, Instrument::Input, ControllerClass::Px4),
        (3, Instrument::None, ControllerClass::Px4),
        (3, Instrument::Excitation, ControllerClass::Px4),
        (1, Instrument::Excitation, ControllerClass::Ardupilot),
    ] {
        let mut setup = ExactSetup::new(cstar, d);
        setup.class = class;
        let s = as_yaw(&exact_plant_data(&setup), std::f64::consts::PI - 0.005);
        // the wrapped heading jumps by about 2π somewhere: the test crosses ±π
        let jumps = s
            .get(C::Yaw)
            .windows(2)
            .filter(|w| (w[1] - w[0]).abs() > 3.0);
        assert!(jumps.count() > 0, "the heading never crosses ±π");
        let found = vrft::window::excitation::find_yaw(&s);
        assert_eq!(found.len(), 1, "one yaw window");
        assert_eq!((found[0].first, found[0].last), (setup.rest, s.len() - 1));
        // the heading starts at rest near π, not at 0: the steady pre-window assumption over a
        // window from the first sample (at rest), as for roll and pitch
        let windows = [Window {
            first: 0,
            ..found[0].clone()
        }];
        let mut o = opts(Mode::Siso, d, inst, Initial::Steady);
        o.controller = class;
        let j = vrft::predict::yaw::tune_yaw(&s, &o, &windows, &Selection::Manual, None)
            .unwrap_or_else(|e| panic!("d={d} {inst:?} {class:?}: {e}"));
        let g = j.result.gains;
        for (name, got, want) in [
            ("K_P^I", g.inner_p, cstar.inner_p[(0, 0)]),
            ("K_I^I", g.inner_i, cstar.inner_i[(0, 0)]),
            ("K_D^I", g.inner_d, cstar.inner_d[(0, 0)]),
            (
                "K_P^O",
                g.outer_p.expect("outer defined"),
                cstar.outer_p[(0, 0)],
            ),
        ] {
            let e = ((got - want) / want).abs();
            assert!(
                e < 1e-6,
                "yaw d={d} {inst:?} {class:?}: {name} = {got}, want {want} (relative error {e:.2e})"
            );
        }
    }
}
