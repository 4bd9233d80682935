//! Which samples may be used (METHOD §15): the vehicle's class, and the spans where the log
//! shows it armed, airborne and (for a VTOL) in multicopter flight. Log mappers record each state
//! as it changes ([`StateTrack`]); the result ([`FlightState`]) travels with the signals to window
//! selection, which uses only samples where the vehicle flew as a multicopter.
//!
//! A state the log does not record is `None` and does not restrict anything (a CSV, or a log
//! without status messages, is treated as flying throughout; `inspect` says so).

use crate::units::Seconds;

/// What kind of vehicle wrote the log, as far as it says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VehicleClass {
    /// A multirotor: what vrft tunes.
    Multicopter,
    /// A VTOL: only its multicopter phases are used.
    Vtol,
    /// A fixed-wing aircraft.
    Plane,
    /// A traditional helicopter (swashplate): not the paper's plant.
    Helicopter,
    /// A ground rover or a boat.
    Rover,
    /// A submarine.
    Sub,
    /// Something else (tracker, blimp, ground station…).
    Other,
    /// The log does not say.
    #[default]
    Unknown,
}

impl VehicleClass {
    /// Lower-case name, as `inspect` shows it.
    pub fn name(self) -> &'static str {
        match self {
            VehicleClass::Multicopter => "multicopter",
            VehicleClass::Vtol => "vtol",
            VehicleClass::Plane => "plane",
            VehicleClass::Helicopter => "helicopter",
            VehicleClass::Rover => "rover",
            VehicleClass::Sub => "sub",
            VehicleClass::Other => "other",
            VehicleClass::Unknown => "unknown",
        }
    }

    /// True for the classes whose attitude loops vrft may tune (multicopter, VTOL, unknown).
    pub fn tunable(self) -> bool {
        matches!(
            self,
            VehicleClass::Multicopter | VehicleClass::Vtol | VehicleClass::Unknown
        )
    }
}

/// A span of the vehicle clock, seconds; open ends are ±infinity.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TimeSpan {
    /// Start, seconds (−∞: from before the log's first record of the state).
    pub start_s: Seconds,
    /// End, seconds (+∞: to the end of the log).
    pub end_s: Seconds,
}

impl TimeSpan {
    /// True when `t` lies in the span (ends included).
    pub fn contains(&self, t: Seconds) -> bool {
        self.start_s <= t && t <= self.end_s
    }
}

/// The changes of one boolean state, in time order, as a mapper meets them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StateTrack {
    changes: Vec<(Seconds, bool)>,
    records: u64,
}

impl StateTrack {
    /// Takes one record of the state (non-finite times are ignored).
    pub fn push(&mut self, t: Seconds, on: bool) {
        if !t.is_finite() {
            return;
        }
        self.records += 1;
        if self.changes.last().is_none_or(|&(_, last)| last != on) {
            self.changes.push((t, on));
        }
    }

    /// True when some record had the state `on`.
    pub fn has(&self, on: bool) -> bool {
        self.changes.iter().any(|c| c.1 == on)
    }

    /// True when no record was taken.
    pub fn is_empty(&self) -> bool {
        self.records == 0
    }

    /// The spans where the state was on (None when the log never recorded it). The first
    /// record's state holds from −∞, the last one's to +∞.
    pub fn spans(&self) -> Option<Vec<TimeSpan>> {
        if self.is_empty() {
            return None;
        }
        let mut out = Vec::new();
        for (i, &(t, on)) in self.changes.iter().enumerate() {
            if !on {
                continue;
            }
            let start = if i == 0 { f64::NEG_INFINITY } else { t };
            let end = self.changes.get(i + 1).map_or(f64::INFINITY, |c| c.0);
            out.push(TimeSpan {
                start_s: start,
                end_s: end,
            });
        }
        Some(out)
    }
}

/// Where and when the vehicle flew, from the log (METHOD §15).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FlightState {
    /// What the vehicle is.
    pub vehicle: VehicleClass,
    /// What in the log told the class (`vehicle_status.system_type 2`, `HEARTBEAT type 13`…).
    pub vehicle_source: Option<String>,
    /// Armed spans; None when the log does not record arming.
    pub armed: Option<Vec<TimeSpan>>,
    /// Airborne spans; None when the log does not record landing.
    pub airborne: Option<Vec<TimeSpan>>,
    /// VTOL only: the spans in multicopter (rotary-wing, not transitioning) flight.
    pub multicopter: Option<Vec<TimeSpan>>,
    /// The messages the states were read from.
    pub sources: Vec<String>,
}

/// Intersection of two sorted, disjoint span lists.
fn intersect(a: &[TimeSpan], b: &[TimeSpan]) -> Vec<TimeSpan> {
    let mut out = Vec::new();
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        let s = a[i].start_s.max(b[j].start_s);
        let e = a[i].end_s.min(b[j].end_s);
        if s <= e {
            out.push(TimeSpan {
                start_s: s,
                end_s: e,
            });
        }
        if a[i].end_s < b[j].end_s {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

impl FlightState {
    /// True when the log records none of the states (treated as flying throughout).
    pub fn unknown(&self) -> bool {
        self.armed.is_none() && self.airborne.is_none() && self.multicopter.is_none()
    }

    /// The spans where the vehicle was armed, airborne and (VTOL) a multicopter; None when the
    /// log records none of those states.
    pub fn flying(&self) -> Option<Vec<TimeSpan>> {
        let lists = [&self.armed, &self.airborne, &self.multicopter];
        let mut acc: Option<Vec<TimeSpan>> = None;
        for l in lists.into_iter().flatten() {
            acc = Some(match acc {
                None => l.clone(),
                Some(a) => intersect(&a, l),
            });
        }
        acc
    }

    /// Why the vehicle was not flying at `t` (None when it was, or when the log does not say).
    pub fn not_flying_at(&self, t: Seconds) -> Option<&'static str> {
        let outside = |l: &Option<Vec<TimeSpan>>| {
            l.as_ref().is_some_and(|v| !v.iter().any(|s| s.contains(t)))
        };
        if outside(&self.armed) {
            Some("the vehicle was disarmed")
        } else if outside(&self.airborne) {
            Some("the vehicle was on the ground")
        } else if outside(&self.multicopter) {
            Some("the VTOL was not in multicopter flight")
        } else {
            None
        }
    }

    /// Per-sample mask of `time`: true where the vehicle flew (all true when the log does not
    /// say).
    pub fn mask(&self, time: &[Seconds]) -> Vec<bool> {
        match self.flying() {
            None => vec![true; time.len()],
            Some(spans) => time
                .iter()
                .map(|&t| spans.iter().any(|s| s.contains(t)))
                .collect(),
        }
    }
}

/// Spans clipped to `[t0, t1]` for display (open ends become the record's ends).
pub fn clip(spans: &[TimeSpan], t0: Seconds, t1: Seconds) -> Vec<TimeSpan> {
    spans
        .iter()
        .filter(|s| s.end_s >= t0 && s.start_s <= t1)
        .map(|s| TimeSpan {
            start_s: s.start_s.max(t0),
            end_s: s.end_s.min(t1),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_track_gives_spans_with_open_ends() {
        let mut t = StateTrack::default();
        assert_eq!(t.spans(), None);
        for (s, on) in [
            (1.0, false),
            (2.0, true),
            (3.0, true),
            (5.0, false),
            (7.0, true),
        ] {
            t.push(s, on);
        }
        let sp = t.spans().unwrap();
        assert_eq!(sp.len(), 2);
        assert_eq!((sp[0].start_s, sp[0].end_s), (2.0, 5.0));
        assert_eq!((sp[1].start_s, sp[1].end_s), (7.0, f64::INFINITY));
        let mut never = StateTrack::default();
        never.push(1.0, false);
        assert_eq!(never.spans(), Some(vec![]));
    }

    #[test]
    fn flying_is_armed_and_airborne_and_multicopter() {
        let span = |a, b| TimeSpan {
            start_s: a,
            end_s: b,
        };
        let f = FlightState {
            armed: Some(vec![span(0.0, 10.0), span(20.0, 30.0)]),
            airborne: Some(vec![span(2.0, 25.0)]),
            ..FlightState::default()
        };
        assert_eq!(f.flying().unwrap(), vec![span(2.0, 10.0), span(20.0, 25.0)]);
        assert_eq!(
            f.mask(&[1.0, 3.0, 15.0, 21.0]),
            vec![false, true, false, true]
        );
        assert_eq!(f.not_flying_at(15.0), Some("the vehicle was disarmed"));
        assert_eq!(f.not_flying_at(1.0), Some("the vehicle was on the ground"));
        assert_eq!(f.not_flying_at(3.0), None);
        assert!(FlightState::default().flying().is_none());
        assert_eq!(FlightState::default().mask(&[1.0]), vec![true]);
    }
}
