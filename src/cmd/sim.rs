//! `vrft sim`: fly an experiment on the simulated vehicle with the baseline or given gains and
//! write the canonical CSV (atomically; never over an existing file without --force). A summary
//! of what was flown goes to stderr.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::cli::{ExperimentArg, LogFormatArg, SimArgs};
use vrft::signals::{Axis, Signals};
use vrft::sim::{Experiment, ExperimentKind, Noise, Vehicle};
use vrft::vrft::Gains;

/// Runs `vrft sim`.
pub fn run(a: SimArgs, quiet: bool) -> anyhow::Result<()> {
    let to_stdout = a.output.as_os_str() == "-";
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
        None => vrft::sim::GainSet {
            gains: Gains::baseline(),
            controller: None,
        },
    };
    let gains = set.gains;
    let experiment = build_experiment(&a)?;
    let class = set.form(super::validate::class_of(a.controller));
    let pilot = pilot_of(&a)?;
    let sig = match pilot {
        None => vrft::sim::simulate_with(&vehicle, &gains, class, &experiment, a.seed),
        // issue 9: the pilot model flies the experiment's set-points
        Some(p) => experiment
            .inputs(vehicle.ts, &mut vrft::sim::experiment_rng(a.seed))
            .and_then(|mut inp| {
                p.apply(&mut inp, vehicle.ts, a.seed)?;
                vrft::sim::simulate_inputs(
                    &vehicle,
                    &gains,
                    class,
                    &inp,
                    experiment.start_time,
                    a.seed,
                )
            }),
    }
    .context("the simulation failed")?;
    if to_stdout {
        let stdout = std::io::stdout();
        vrft::signals::csv::write(&sig, stdout.lock()).context("cannot write to stdout")?;
    } else {
        let ap_params = vrft::log::ardupilot::ArdupilotParams::params_for(&gains, sig.ts);
        let none = std::collections::BTreeMap::new();
        write_atomic(&a.output, a.force, |f| {
            let mut bw = std::io::BufWriter::new(f);
            match format {
                LogFormatArg::Csv => vrft::signals::csv::write(&sig, &mut bw)?,
                LogFormatArg::Ulg => vrft::log::ulog::write(&sig, &none, &mut bw)?,
                LogFormatArg::Bin => vrft::log::dataflash::write(&sig, &ap_params, &mut bw)?,
                LogFormatArg::Tlog => vrft::log::tlog::write(&sig, &mut bw)?,
                LogFormatArg::Mcap => vrft::log::mcap::write(&sig, &mut bw)
                    .map_err(|e| std::io::Error::other(e.to_string()))?,
            }
            bw.flush()
        })?;
    }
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

/// The pilot of `--pilot` (issue 9), or None.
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
    e.validate()?;
    Ok(e)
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

/// Writes through a temporary file in the destination's directory, then renames it into place,
/// so a reader never sees a half-written file. Without `force` an existing file is kept (the
/// final step is a hard link, which fails if the name exists, so a file created meanwhile is not
/// clobbered either).
fn write_atomic(
    path: &Path,
    force: bool,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    if !force && path.exists() {
        bail!("`{}` exists; pass --force to overwrite it", path.display());
    }
    let name = path
        .file_name()
        .with_context(|| format!("`{}` is not a file name", path.display()))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = dir.join(tmp_name);
    let result = (|| -> anyhow::Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .with_context(|| format!("cannot create `{}`", tmp.display()))?;
        write(&mut f).with_context(|| format!("cannot write `{}`", tmp.display()))?;
        f.flush()
            .and_then(|()| f.sync_all())
            .with_context(|| format!("cannot write `{}`", tmp.display()))?;
        drop(f);
        if force {
            std::fs::rename(&tmp, path).with_context(|| {
                format!("cannot move `{}` to `{}`", tmp.display(), path.display())
            })?;
            return Ok(());
        }
        match std::fs::hard_link(&tmp, path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                bail!("`{}` exists; pass --force to overwrite it", path.display())
            }
            Err(_) => {
                // a file system without hard links: check, then rename
                if path.exists() {
                    bail!("`{}` exists; pass --force to overwrite it", path.display());
                }
                std::fs::rename(&tmp, path).with_context(|| {
                    format!("cannot move `{}` to `{}`", tmp.display(), path.display())
                })
            }
        }
    })();
    let _ = std::fs::remove_file(&tmp);
    result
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
        let sat = sig
            .get(axis.cmd())
            .iter()
            .filter(|x| x.abs() >= lim)
            .count();
        if sat > 0 {
            s.push_str(&format!(
                "\nwarning: the {} moment command saturated on {sat} samples (limit {lim})",
                axis.name()
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions() {
        assert_eq!(
            output_format(Path::new("a/b.csv"), None).unwrap(),
            LogFormatArg::Csv
        );
        assert_eq!(
            output_format(Path::new("b.CSV"), None).unwrap(),
            LogFormatArg::Csv
        );
        assert_eq!(
            output_format(Path::new("b.ulg"), None).unwrap(),
            LogFormatArg::Ulg
        );
        assert_eq!(
            output_format(Path::new("b.BIN"), None).unwrap(),
            LogFormatArg::Bin
        );
        assert_eq!(
            output_format(Path::new("b.tlog"), None).unwrap(),
            LogFormatArg::Tlog
        );
        assert_eq!(
            output_format(Path::new("b.mcap"), None).unwrap(),
            LogFormatArg::Mcap
        );
        assert_eq!(
            output_format(Path::new("b.dat"), Some(LogFormatArg::Ulg)).unwrap(),
            LogFormatArg::Ulg
        );
        let e = output_format(Path::new("b"), None).unwrap_err();
        assert!(e.to_string().contains("--format"));
    }

    #[test]
    fn atomic_write_refuses_to_clobber() {
        let dir = std::env::temp_dir().join(format!("vrft-sim-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.csv");
        let _ = std::fs::remove_file(&p);
        write_atomic(&p, false, |f| f.write_all(b"one")).unwrap();
        let e = write_atomic(&p, false, |f| f.write_all(b"two")).unwrap_err();
        assert!(e.to_string().contains("--force"));
        assert_eq!(std::fs::read(&p).unwrap(), b"one");
        write_atomic(&p, true, |f| f.write_all(b"three")).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"three");
        // a failing writer leaves neither the file nor a temporary behind
        let q = dir.join("y.csv");
        assert!(write_atomic(&q, false, |_| Err(std::io::Error::other("disk full"))).is_err());
        assert!(!q.exists());
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
