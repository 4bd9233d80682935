//! `vrft demo`: the README's first command. Simulates the paper's identification flight (PRBS on
//! roll then pitch, then on yaw; Table 1 and yaw baselines flying), tunes SISO and MIMO as `vrft tune` does by default
//! (the reference models chosen on the identified plant model, METHOD §11-§13, every check of
//! the gate applied), shows the prediction next to the log's controller, then flies the doublets
//! in the simulator with the tuned gains and with the baseline (roll, pitch, then yaw) and prints
//! the flown numbers next to the predicted ones; last, one line on what the paper's fixed models
//! give. Needs no file and no network.

use anyhow::Context;
use vrft::pipeline::TuningRequest;
use vrft::predict::judge::{tune_judged, Baseline, Judged, Selection};
use vrft::predict::yaw::YawJudged;
use vrft::predict::Grid;
use vrft::report::verdict::Judgement;
use vrft::report::yaw::YawReport;
use vrft::report::{render_tune, Format, TuneReport};
use vrft::signals::{Axis, Signals};
use vrft::sim::validation::{comparison_table, validate_autopilot, Options, Validation};
use vrft::sim::{simulate, Autopilot, Experiment, Vehicle};
use vrft::vrft::eval::ScoredAxis;
use vrft::vrft::{ControllerClass, Gains, Mode, TuneOptions, YawGains};

use super::output::Output;
use crate::cli::DemoArgs;

fn baseline() -> Baseline {
    Baseline {
        gains: Gains::baseline(),
        class: ControllerClass::Px4,
    }
}

/// Runs `vrft demo`.
pub fn run(a: DemoArgs, quiet: bool) -> anyhow::Result<()> {
    let out = match &a.gains {
        Some(p) => Some(Output::check(Some(p), a.force, &[])?),
        None => None,
    };
    let vehicle = Vehicle::default();
    println!("vrft demo: closed-loop VRFT on a simulated ADAM-0-like quadrotor (1.45 kg, 250 Hz)");
    println!("1. identification flight: PRBS (amplitude 0.15) on the roll moment, then on the pitch moment,");
    println!(
        "   then (0.3) on the yaw moment, added at the mixer while the Table 1 baseline and the untuned"
    );
    println!("   yaw baseline fly; sensor noise on angles and rates.");
    let experiment = Experiment::prbs().with_yaw();
    let flight = simulate(&vehicle, &Gains::baseline(), &experiment, a.seed)
        .context("simulating the identification flight")?;
    println!(
        "   {} samples, {:.1} s of flight",
        flight.len(),
        flight.len() as f64 * flight.ts
    );
    println!("\n2. tuning as `vrft tune` does by default: a plant model of the rate loop fitted on the windows");
    println!("   (for prediction only), every candidate pair of reference models tuned and predicted, the");
    println!("   admissible one with the smallest predicted J_r chosen (METHOD §11-§13)\n");
    let yaw = tune_yaw(&flight)?;
    let mut tuned = Vec::new();
    for mode in [Mode::Siso, Mode::Mimo] {
        let (j, rep) = judged(
            &flight,
            mode,
            &Selection::Choose(Grid::default()),
            yaw.as_ref(),
        )?;
        print!("{}", render_tune(&rep, Format::Table)?);
        super::load::warn_all(&rep.warnings, quiet);
        println!();
        tuned.push((j, rep));
    }
    for (j, _) in &tuned {
        super::tune::gate(j, false).context("the demo's tuned controller")?;
    }
    let rows = fly_all(&vehicle, &tuned, a.seed)?;
    print_flown(&rows, &tuned);
    manual_line(&flight)?;
    if let (Some(out), Some((_, rep))) = (out, tuned.last()) {
        out.write(render_tune(rep, Format::Json)?.as_bytes())?;
        if let Some(p) = &a.gains {
            println!(
                "\n   tuned MIMO result written to `{}` (fly it: `vrft validate {}`)",
                p.display(),
                p.display()
            );
        }
    }
    println!("\nNext: `vrft tune YOUR_LOG --mimo`, `vrft eval DOUBLET_LOG`, `vrft --help`.");
    println!("See it plotted: `vrft sim --experiment prbs --seed {} -o id.csv && vrft report id.csv --sim-doublets -o report.html`.", a.seed);
    Ok(())
}

/// One tuning of the flight in `mode`, judged against the Table 1 baseline, with its report;
/// with the yaw tuning `yaw` (the same for both modes: yaw is SISO) when there is one.
fn judged(
    flight: &Signals,
    mode: Mode,
    selection: &Selection,
    yaw: Option<&YawJudged>,
) -> anyhow::Result<(Judged, TuneReport)> {
    let o = TuneOptions {
        mode,
        ..TuneOptions::default()
    };
    let mut j =
        tune_judged(flight, &o, selection, Some(baseline())).context("tuning the demo flight")?;
    j.yaw = yaw.cloned();
    j.result.yaw = yaw.and_then(|y| y.result.gains.to_gains());
    let mut rep = TuneReport::new(&j.result, &[]);
    rep.judge(&Judgement::new(&j, false));
    rep.yaw = j.yaw.as_ref().map(|y| YawReport::new(y, false));
    Ok((j, rep))
}

/// The yaw loop tuned as `vrft tune` tunes it by default on a flight whose yaw was excited (its
/// models chosen on the yaw grid), judged against the yaw baseline that flew.
fn tune_yaw(flight: &Signals) -> anyhow::Result<Option<YawJudged>> {
    let name = std::path::Path::new("the demo flight");
    let loaded = vrft::pipeline::Loaded::from_signals(flight.clone(), Vec::new());
    let prepared = vrft::pipeline::prepare_loaded(name, loaded, &TuningRequest::default())?;
    let plan = prepared.yaw.map(|p| vrft::pipeline::YawPlan {
        baseline: Some(YawGains::baseline()),
        ..p
    });
    let yaw = vrft::pipeline::tune_yaw_plan(name, flight, plan.as_ref())?;
    match yaw.as_ref().and_then(YawJudged::refusal) {
        Some(why) => {
            println!("   the yaw tuning was refused, so yaw flies its baseline below:\n{why}\n");
            Ok(None)
        }
        None => Ok(yaw),
    }
}

/// The doublets flown with the baseline and each tuned controller, scored against the MIMO
/// tuning's reference models.
fn fly_all(
    vehicle: &Vehicle,
    tuned: &[(Judged, TuneReport)],
    seed: u64,
) -> anyhow::Result<Vec<Validation>> {
    let Some((last, _)) = tuned.last() else {
        anyhow::bail!("nothing was tuned");
    };
    let models = (&last.result.inner, &last.result.outer);
    let opts = Options {
        experiment: Experiment::doublet().with_yaw(),
        ..Options::default()
    };
    let fly = |label: &str, ap: Autopilot| -> anyhow::Result<Validation> {
        let v = validate_autopilot(label, vehicle, &ap, models, seed, &opts)?;
        let lost = v
            .failures()
            .find(|j| j.check == vrft::sim::validation::Check::Divergence)
            .map(|j| j.line());
        match lost {
            Some(line) => anyhow::bail!("{label}: {line}"),
            None => Ok(v),
        }
    };
    let mut rows = vec![fly(
        "baseline",
        Autopilot::new(Gains::baseline(), ControllerClass::Px4),
    )?];
    for (label, (j, _)) in ["SISO", "MIMO"].iter().zip(tuned) {
        let g = j
            .result
            .gains
            .to_gains()
            .with_context(|| format!("the {label} outer loop is undefined"))?;
        let ap = Autopilot::new(g, ControllerClass::Px4)
            .with_yaw(tuned_yaw(j).unwrap_or_else(YawGains::baseline));
        rows.push(fly(label, ap)?);
    }
    Ok(rows)
}

/// The yaw gains a tuning gave, when it tuned yaw (the identification flight excites it, so
/// the default tuning does).
fn tuned_yaw(j: &Judged) -> Option<YawGains> {
    j.result.yaw
}

/// The mean J_r of the roll and pitch doublets.
fn mean_j_r(v: &Validation) -> f64 {
    let pair: Vec<f64> = [ScoredAxis::Roll, ScoredAxis::Pitch]
        .iter()
        .filter_map(|a| v.score(*a).map(|s| s.j_r))
        .collect();
    pair.iter().sum::<f64>() / pair.len().max(1) as f64
}

/// The yaw doublet's J_r of a row.
fn yaw_j_r(v: &Validation) -> f64 {
    v.score(ScoredAxis::Yaw).map_or(f64::NAN, |s| s.j_r)
}

/// The flown table, the flown J_r next to the predicted one, and the coupling ratio.
fn print_flown(rows: &[Validation], tuned: &[(Judged, TuneReport)]) {
    println!("3. the doublets (0.42 s, 22.5°) on roll then pitch, then a yaw doublet (2 s, 10°), flown in the");
    println!("   simulator with each controller\n");
    print!("{}", comparison_table(rows));
    print_yaw(rows, tuned);
    println!("\n   J_r (mean of roll and pitch, rad²)  predicted   flown");
    let base_pred = tuned
        .last()
        .and_then(|(j, _)| j.baseline.as_ref())
        .map_or(f64::NAN, |p| p.j_r());
    println!(
        "   {:<30} {:>9.4}   {:.4}",
        "baseline (log's controller)",
        base_pred,
        mean_j_r(&rows[0])
    );
    for (row, (j, _)) in rows[1..].iter().zip(tuned) {
        let pred = j.prediction.as_ref().map_or(f64::NAN, |p| p.j_r());
        let flown = mean_j_r(row);
        println!(
            "   {:<30} {:>9.4}   {:.4}   ({:+.1} % against the baseline flown)",
            format!("tuned {}", row.label),
            pred,
            flown,
            100.0 * (flown / mean_j_r(&rows[0]) - 1.0)
        );
    }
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
}

/// The yaw lines: the tuned yaw loop's flown J_r against the yaw baseline's, or that yaw was
/// not tuned.
fn print_yaw(rows: &[Validation], tuned: &[(Judged, TuneReport)]) {
    let base = yaw_j_r(&rows[0]);
    if tuned.iter().all(|(j, _)| tuned_yaw(j).is_none()) {
        println!(
            "\n   yaw was not tuned: every row flies the untuned yaw baseline (J_r yaw {base:.4} rad²)."
        );
        return;
    }
    for (row, (j, _)) in rows[1..].iter().zip(tuned) {
        match tuned_yaw(j) {
            Some(y) => println!(
                "   yaw tuned with {}: K_P^O {:.3}, K_P^I {:.4}, K_I^I {:.4}, K_D^I {:.5}; J_r yaw {:.4} against the yaw baseline's {base:.4} ({:+.1} %)",
                row.label,
                y.outer_p,
                y.inner_p,
                y.inner_i,
                y.inner_d,
                yaw_j_r(row),
                100.0 * (yaw_j_r(row) / base - 1.0)
            ),
            None => println!("   yaw was not tuned with {}: it flies the yaw baseline", row.label),
        }
    }
}

/// What the paper's fixed models (M_i 20 rad/s, 0.4; M_o 10 rad/s, 0.7) give on this flight, and
/// whether the gate passes them.
fn manual_line(flight: &Signals) -> anyhow::Result<()> {
    let (j, _) = judged(flight, Mode::Mimo, &Selection::Manual, None)?;
    let kd = j.result.gains.inner_d;
    let verdict = if j.failed.is_empty() {
        "passes every check".to_string()
    } else {
        // one entry per check name, counted: the two diagonal K_D^I fail as one name twice
        let mut names: Vec<(&str, usize)> = Vec::new();
        for c in &j.failed {
            match names.iter_mut().find(|(n, _)| *n == c.name()) {
                Some((_, count)) => *count += 1,
                None => names.push((c.name(), 1)),
            }
        }
        let names: Vec<String> = names
            .iter()
            .map(|&(n, count)| match count {
                1 => n.to_string(),
                _ => format!("{n} x{count}"),
            })
            .collect();
        format!(
            "fails {} check(s) ({}), so `vrft tune --inner 20,0.4 --outer 10,0.7` refuses to write it",
            j.failed.len(),
            names.join(", ")
        )
    };
    let jr = j
        .prediction
        .as_ref()
        .map_or("no prediction".to_string(), |p| {
            format!("predicted J_r {:.4}", p.j_r())
        });
    println!(
        "\n4. the paper's manual mode (MIMO, M_i 20 rad/s ζ 0.4, M_o 10 rad/s ζ 0.7): K_D^I diagonal {:.4e} / {:.4e}, {jr}; it {verdict}.",
        kd[(0, 0)],
        kd[(1, 1)]
    );
    Ok(())
}
