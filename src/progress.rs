//! Progress of a run: on a terminal, a bar with the stroke (or time) done, steps per second,
//! the ETA and the current KE/IE; when the output is not a terminal (a log file, CI), a plain
//! line every [`PLAIN_EVERY`]; nothing at all with `--quiet`.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Interval between the plain lines when stderr is not a terminal.
pub const PLAIN_EVERY: Duration = Duration::from_secs(15);

/// Where the run is, at an update.
#[derive(Clone, Copy, Debug, Default)]
pub struct Status {
    /// Step.
    pub step: u64,
    /// Simulated time, s.
    pub t: f64,
    /// Time step, s.
    pub dt: f64,
    /// Punch displacement so far, m (`None`: no punch).
    pub stroke: Option<f64>,
    /// Kinetic over internal energy of the last series sample (`None`: IE still 0).
    pub ke_ie: Option<f64>,
}

enum Mode {
    Off,
    Bar(indicatif::ProgressBar),
    Plain { last: Instant },
}

/// The progress display of a run.
pub struct Progress {
    mode: Mode,
    start: Instant,
    end: f64,
    stroke_end: Option<f64>,
    /// (wall, step) of the previous update, for the step rate.
    prev: (Instant, u64),
    rate: f64,
}

impl Progress {
    /// A display for a run to simulated time `end` (s); `stroke_end` (m) when it has a punch
    /// that reaches it at `end`. `enabled = false` shows nothing.
    pub fn new(enabled: bool, end: f64, stroke_end: Option<f64>) -> Self {
        let mode = if !enabled {
            Mode::Off
        } else if std::io::stderr().is_terminal() {
            let b = indicatif::ProgressBar::new(1000);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:30} {percent:>3}% ETA {eta} {msg}",
                )
                .expect("valid template"),
            );
            Mode::Bar(b)
        } else {
            Mode::Plain {
                last: Instant::now(),
            }
        };
        let now = Instant::now();
        Progress {
            mode,
            start: now,
            end,
            stroke_end,
            prev: (now, 0),
            rate: 0.0,
        }
    }

    /// The fraction done (by simulated time).
    fn fraction(&self, s: &Status) -> f64 {
        if self.end > 0.0 && self.end.is_finite() {
            (s.t / self.end).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// What is done, in words: the stroke for a punch, else the time.
    fn done(&self, s: &Status) -> String {
        match (s.stroke, self.stroke_end) {
            (Some(d), Some(e)) => format!("stroke {:.2}/{:.1} mm", d * 1e3, e * 1e3),
            (Some(d), None) => format!(
                "stroke {:.2} mm · t {:.4e}/{:.3e} s",
                d * 1e3,
                s.t,
                self.end
            ),
            _ => format!("t {:.4e}/{:.3e} s", s.t, self.end),
        }
    }

    fn message(&self, s: &Status) -> String {
        let ke = s
            .ke_ie
            .map_or("KE/IE –".to_string(), |r| format!("KE/IE {r:.2e}"));
        format!(
            "{} · step {} · {:.0} steps/s · dt {:.2e} s · {ke}",
            self.done(s),
            s.step,
            self.rate,
            s.dt
        )
    }

    /// Shows the status (call it every few dozen steps).
    pub fn update(&mut self, s: &Status) {
        if matches!(self.mode, Mode::Off) {
            return;
        }
        let now = Instant::now();
        let (t0, k0) = self.prev;
        let dt = now.duration_since(t0).as_secs_f64();
        if dt >= 0.5 || self.rate == 0.0 {
            if dt > 0.0 && s.step > k0 {
                let r = (s.step - k0) as f64 / dt;
                // Smoothed over a few updates.
                self.rate = if self.rate > 0.0 {
                    0.7 * self.rate + 0.3 * r
                } else {
                    r
                };
            }
            self.prev = (now, s.step);
        }
        let frac = self.fraction(s);
        let msg = self.message(s);
        match &mut self.mode {
            Mode::Off => {}
            Mode::Bar(b) => {
                b.set_position((frac * 1000.0) as u64);
                b.set_message(msg);
            }
            Mode::Plain { last } => {
                if now.duration_since(*last) >= PLAIN_EVERY {
                    *last = now;
                    let wall = now.duration_since(self.start).as_secs_f64();
                    let eta = if frac > 0.0 {
                        format_duration(wall * (1.0 - frac) / frac)
                    } else {
                        "–".into()
                    };
                    eprintln!(
                        "progress: {:5.1} % · {msg} · elapsed {} · ETA {eta}",
                        100.0 * frac,
                        format_duration(wall)
                    );
                }
            }
        }
    }

    /// Clears the bar (the plain mode prints nothing more).
    pub fn finish(&self) {
        if let Mode::Bar(b) = &self.mode {
            b.finish_and_clear();
        }
    }
}

/// "1h02m", "3m05s", "42s".
pub fn format_duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "–".into();
    }
    let s = s.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations() {
        assert_eq!(format_duration(42.2), "42s");
        assert_eq!(format_duration(185.0), "3m05s");
        assert_eq!(format_duration(3720.0), "1h02m");
    }

    #[test]
    fn message_has_stroke_rate_and_energy_ratio() {
        let mut p = Progress::new(false, 2e-3, Some(0.04));
        p.rate = 2300.0;
        let m = p.message(&Status {
            step: 100,
            t: 1e-3,
            dt: 1e-8,
            stroke: Some(0.02),
            ke_ie: Some(0.0123),
        });
        assert!(m.contains("stroke 20.00/40.0 mm"), "{m}");
        assert!(
            m.contains("2300 steps/s") && m.contains("KE/IE 1.23e-2"),
            "{m}"
        );
    }
}
