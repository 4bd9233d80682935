//! `vrft sim`: fly an experiment on the simulated vehicle with the baseline or given gains and
//! write the canonical CSV (atomically; never over an existing file without --force). A summary
//! of what was flown goes to stderr.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::output;
use crate::cli::{ExperimentArg, LogFormatArg, SimArgs};
use vrft::signals::{Axis, Channel, Signals};
use vrft::sim::{Experiment, ExperimentKind, Noise, Vehicle};

/// Runs `vrft sim`.
pub fn run(a: SimArgs, quiet: bool) -> anyhow::Result<()> {
    let inputs: Vec<&Path> = [a.vehicle.as_ref(), a.gains.as_ref()]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    let out = output::Output::check(Some(&a.output), a.force, &inputs)?;
    let to_stdout = out.is_stdout();
    let format = if to_stdout {
        LogFormatArg::Csv
    } else {
        output_format(&a.output, a.log_format)?
    };
    let mut vehicle = match &a.vehicle {
        Some(p) => Vehicle::read(p)?,
        None => Vehicle::default(),
    };
    if a.no_noise {
        vehicle.noise = Noise {
            angle: 0.0,
            rate: 0.0,
        };
    }
    let set = match &a.gains {
        Some(p) => vrft::sim::read_gain_set(p)?,
        None => vrft::sim::GainSet::baseline(),
    };
    let gains = set.gains;
    let experiment = build_experiment(&a)?;
    let class = set.form(super::validate::class_of(a.controller));
    let ap = vrft::sim::Autopilot::new(gains, class).with_yaw(set.yaw_or_baseline());
    let pilot = pilot_of(&a)?;
    let sig = experiment
        .inputs(vehicle.ts, &mut vrft::sim::experiment_rng(a.seed))
        .and_then(|mut inp| {
            if let Some(p) = &pilot {
                // the pilot model flies the experiment's set-points
                p.apply(&mut inp, vehicle.ts, a.seed)?;
            }
            vrft::sim::simulate_autopilot(&vehicle, &ap, &inp, experiment.start_time, a.seed)
        })
        .context("the simulation failed")?;
    let ap_params = vrft::log::ardupilot::ArdupilotParams::params_for(&gains, sig.ts);
    let none = std::collections::BTreeMap::new();
    out.write_with(|w| match format {
        LogFormatArg::Csv => vrft::signals::csv::write(&sig, w),
        LogFormatArg::Ulg => vrft::log::ulog::write(&sig, &none, w),
        LogFormatArg::Bin => vrft::log::dataflash::write(&sig, &ap_params, w),
        LogFormatArg::Tlog => vrft::log::tlog::write(&sig, w),
        LogFormatArg::Mcap => {
            // the MCAP writer seeks back to patch its summary: build it in memory
            let mut buf = std::io::Cursor::new(Vec::new());
            vrft::log::mcap::write(&sig, &mut buf)
                .map_err(|e| std::io::Error::other(e.to_string()))?;
            w.write_all(buf.get_ref())
        }
    })?;
    if !quiet {
        eprintln!(
            "{}",
            summary(&sig, &experiment, &vehicle, (a.seed, class), &a.output)
        );
        if let Some(p) = pilot {
            eprintln!(
                "pilot: trim roll {:.2}° pitch {:.2}°, stick wander {:.2}°, stick noise {:.3}°, steps ramped over {} s (the set-point is never exactly 0: `vrft windows` shows what the detector finds)",
                p.trim[0].to_degrees(),
                p.trim[1].to_degrees(),
                p.wander.to_degrees(),
                p.noise.to_degrees(),
                p.ramp_s
            );
        }
    }
    Ok(())
}

/// The pilot of `--pilot`, or None.
fn pilot_of(a: &SimArgs) -> anyhow::Result<Option<vrft::sim::pilot::Pilot>> {
    if !a.pilot {
        return Ok(None);
    }
    let parts: Vec<Option<f64>> = a
        .pilot_trim
        .split(',')
        .map(|p| p.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect();
    let [Some(r), Some(p)] = parts.as_slice() else {
        bail!(
            "--pilot-trim `{}` is not ROLL,PITCH in degrees (e.g. 1.5,-2)",
            a.pilot_trim
        );
    };
    let pilot = vrft::sim::pilot::Pilot {
        trim: [r.to_radians(), p.to_radians()],
        wander: a.pilot_wander.to_radians(),
        noise: a.pilot_noise.to_radians(),
        ..Default::default()
    };
    pilot.validate()?;
    Ok(Some(pilot))
}

fn build_experiment(a: &SimArgs) -> anyhow::Result<Experiment> {
    let mut e = match a.experiment {
        ExperimentArg::Prbs => Experiment::prbs(),
        ExperimentArg::Chirp => Experiment::chirp(),
        ExperimentArg::Doublet => Experiment::doublet(),
    };
    match &mut e.kind {
        ExperimentKind::Prbs(p) => {
            if let Some(d) = a.duration {
                p.duration = d;
            }
            if let Some(x) = a.amplitude {
                p.amplitude = x;
            }
        }
        ExperimentKind::Chirp(c) => {
            if let Some(d) = a.duration {
                c.duration = d;
                // keep ArduPilot's shape on a shorter record: fades and dwell scale with it
                let k = (d / 20.0).min(1.0);
                c.fade_in *= k;
                c.fade_out *= k;
                c.const_freq *= k;
            }
            if let Some(x) = a.amplitude {
                c.amplitude = x;
            }
        }
        ExperimentKind::Doublet(dbl) => {
            if a.duration.is_some() {
                bail!("--duration applies to prbs and chirp; a doublet lasts its 0.42 s period");
            }
            if let Some(x) = a.amplitude {
                dbl.amplitude = x.to_radians();
            }
        }
        ExperimentKind::Step(_) | ExperimentKind::Hover(_) => {}
    }
    let axes = a.axes.axes.unwrap_or_default();
    e.axes = axes.pair_axes();
    if axes.yaw {
        e = e.with_yaw();
        if let Some(x) = a.yaw_amplitude {
            e.yaw = e.yaw.map(|k| yaw_level(k, x));
        }
    } else if a.yaw_amplitude.is_some() {
        bail!(
            "--yaw-amplitude sets the yaw segment: add yaw to --axes (e.g. --axes roll,pitch,yaw)"
        );
    }
    e.validate()?;
    Ok(e)
}

/// The yaw segment `kind` at level `x` (normalised moment; degrees for a doublet). The duration
/// (`--duration`) is the roll/pitch segments' own, which `with_yaw` copied.
fn yaw_level(kind: ExperimentKind, x: f64) -> ExperimentKind {
    match kind {
        ExperimentKind::Prbs(p) => ExperimentKind::Prbs(vrft::sim::Prbs { amplitude: x, ..p }),
        ExperimentKind::Chirp(c) => ExperimentKind::Chirp(vrft::sim::Chirp { amplitude: x, ..c }),
        ExperimentKind::Doublet(d) => ExperimentKind::Doublet(vrft::sim::Doublet {
            amplitude: x.to_radians(),
            ..d
        }),
        other => other,
    }
}

fn output_format(path: &Path, given: Option<LogFormatArg>) -> anyhow::Result<LogFormatArg> {
    if let Some(f) = given {
        return Ok(f);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    Ok(match ext.as_deref() {
        Some("csv") => LogFormatArg::Csv,
        Some("ulg") => LogFormatArg::Ulg,
        Some("bin") => LogFormatArg::Bin,
        Some("tlog") => LogFormatArg::Tlog,
        Some("mcap") => LogFormatArg::Mcap,
        _ => bail!(
            "`{}`: cannot tell the output format from the extension; name it *.csv, *.ulg, *.bin, *.tlog or *.mcap, or pass --format",
            path.display()
        ),
    })
}

fn summary(
    sig: &Signals,
    e: &Experiment,
    v: &Vehicle,
    (seed, class): (u64, vrft::vrft::ControllerClass),
    out: &Path,
) -> String {
    let n = sig.len();
    let t0 = sig.time_s.first().copied().unwrap_or(0.0);
    let t1 = sig.time_s.last().copied().unwrap_or(0.0);
    let dest = if out.as_os_str() == "-" {
        "stdout".to_string()
    } else {
        format!("`{}`", out.display())
    };
    let mut s = format!(
        "vrft sim: {} flight, {n} samples at {} Hz ({t0:.3}-{t1:.3} s), seed {seed}, {} controller, written to {dest}",
        e.kind.name(),
        (1.0 / sig.ts).round(),
        vrft::sim::validation::form_name(class),
    );
    let lim = v.moment_limit;
    for axis in Axis::BOTH {
        saturation_line(&mut s, sig.get(axis.cmd()), axis.name(), lim);
    }
    saturation_line(&mut s, sig.get(Channel::YawCmd), "yaw", lim);
    s
}

/// Appends a warning line when `cmd` reaches the moment limit.
fn saturation_line(s: &mut String, cmd: &[f64], axis: &str, lim: f64) {
    let sat = cmd.iter().filter(|x| x.abs() >= lim).count();
    if sat > 0 {
        s.push_str(&format!(
            "\nwarning: the {axis} moment command saturated on {sat} samples (limit {lim})"
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions() {
        use LogFormatArg::*;
        for (path, want) in [
            ("a/b.csv", Csv),
            ("b.CSV", Csv),
            ("b.ulg", Ulg),
            ("b.BIN", Bin),
            ("b.tlog", Tlog),
            ("b.mcap", Mcap),
        ] {
            assert_eq!(
                output_format(Path::new(path), None).unwrap(),
                want,
                "{path}"
            );
        }
        assert_eq!(
            output_format(Path::new("b.dat"), Some(LogFormatArg::Ulg)).unwrap(),
            LogFormatArg::Ulg
        );
        let e = output_format(Path::new("b"), None).unwrap_err();
        assert!(e.to_string().contains("--format"));
    }
}
