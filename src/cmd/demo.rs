//! `vrft demo`: the README's first command. Simulates the paper's identification flight (PRBS on
//! roll then pitch, Table 1 baseline flying), tunes SISO and MIMO with the paper's reference
//! models, flies the doublets with both and the baseline, and prints the gains and the
//! comparison. Needs no file and no network.

use anyhow::Context;
use vrft::report::{render_tune, Format, TuneReport};
use vrft::signals::Axis;
use vrft::sim::validation::{comparison_table, validate};
use vrft::sim::{simulate, Experiment, Vehicle};
use vrft::vrft::{tune, ControllerClass, Gains, Mode, TuneOptions};

use crate::cli::DemoArgs;

/// Runs `vrft demo`.
pub fn run(a: DemoArgs, quiet: bool) -> anyhow::Result<()> {
    let vehicle = Vehicle::default();
    println!("vrft demo: closed-loop VRFT on a simulated ADAM-0-like quadrotor (1.45 kg, 250 Hz)");
    println!("1. identification flight: PRBS (amplitude 0.15) on the roll moment, then on the pitch moment,");
    println!(
        "   added at the mixer while the Table 1 baseline flies; sensor noise on angles and rates."
    );
    let flight = simulate(&vehicle, &Gains::baseline(), &Experiment::prbs(), a.seed)
        .context("simulating the identification flight")?;
    println!(
        "   {} samples, {:.1} s of flight",
        flight.len(),
        flight.len() as f64 * flight.ts
    );
    let mut results = Vec::new();
    for mode in [Mode::Siso, Mode::Mimo] {
        let o = TuneOptions {
            mode,
            ..TuneOptions::default()
        };
        let r = tune(&flight, &o).context("tuning the demo flight")?;
        results.push(r);
    }
    println!("\n2. tuning (instrument: the logged excitation, l = 10; M_i: 20 rad/s, 0.4; M_o: 10 rad/s, 0.7)\n");
    for r in &results {
        let rep = TuneReport::new(r, &[]);
        print!("{}", render_tune(&rep, Format::Table)?);
        super::load::warn_all(&rep.warnings, quiet);
        println!();
    }
    let mi = results[0].inner.clone();
    let mo = results[0].outer.clone();
    println!(
        "3. validation: doublets (0.42 s, 22.5°) on roll then pitch, flown with each controller\n"
    );
    let mut rows = vec![validate(
        "baseline",
        &vehicle,
        &Gains::baseline(),
        ControllerClass::Px4,
        &mi,
        &mo,
        a.seed,
    )?];
    for (label, r) in ["SISO", "MIMO"].iter().zip(&results) {
        let g = r
            .gains
            .to_gains()
            .with_context(|| format!("the {label} outer loop is undefined"))?;
        rows.push(validate(
            label,
            &vehicle,
            &g,
            ControllerClass::Px4,
            &mi,
            &mo,
            a.seed,
        )?);
    }
    print!("{}", comparison_table(&rows));
    let ratio = |ax: Axis| -> f64 {
        match (rows[1].coupling(ax), rows[2].coupling(ax)) {
            (Some(s), Some(m)) if m > 0.0 => s / m,
            _ => f64::NAN,
        }
    };
    println!(
        "\n   MIMO tuning cuts the cross-axis coupling {:.1}x (roll doublet) and {:.1}x (pitch doublet) against SISO tuning.",
        ratio(Axis::Roll),
        ratio(Axis::Pitch)
    );
    println!("\nNext: `vrft tune YOUR_LOG --mimo`, `vrft eval DOUBLET_LOG`, `vrft --help`.");
    println!("See it plotted: `vrft sim --experiment prbs --seed {} -o id.csv && vrft report id.csv --sim-doublets -o report.html`.", a.seed);
    Ok(())
}
