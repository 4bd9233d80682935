//! `vrft windows`: every excitation window, marker span, broadband span, doublet, pulse and
//! 3-2-1-1 found in a flight, what was refused and why, and the `--window` arguments that pin
//! them.

use vrft::report::{render_windows, WindowsReport};
use vrft::signals::Channel;
use vrft::window::select::survey;

use super::{load, output};
use crate::cli::{WindowsArgs, WindowsFormat};

/// Runs `vrft windows`.
pub fn run(a: WindowsArgs, quiet: bool) -> anyhow::Result<()> {
    let out = output::Output::check(a.output.as_deref(), a.force, &[a.file.as_path()])?;
    let needed = [
        Channel::Roll,
        Channel::Pitch,
        Channel::RollSp,
        Channel::PitchSp,
        Channel::RollCmd,
        Channel::PitchCmd,
    ];
    let ropts = a.select.read_options();
    let loaded = load::load(&a.file, &needed, None, &ropts)?;
    let s = &loaded.signals;
    let sv = survey(s, &loaded.markers);
    // tune's and eval's rate rule, so that what is listed here is what they will do
    let mut warnings = loaded.warnings.clone();
    for why in [&loaded.inner_refusal, &loaded.outer_refusal]
        .into_iter()
        .flatten()
    {
        warnings.push(vrft::Warning::WillRefuse {
            commands: "tune and eval",
            why: why.clone(),
        });
    }
    let report = WindowsReport::new(&sv, s, &warnings);
    load::warn_all(&report.warnings, quiet);
    let text = render_windows(&report, a.format == WindowsFormat::Json)?;
    out.write(text.as_bytes())
}
