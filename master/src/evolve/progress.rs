//! The progress bar of a run or a grid on a terminal: evaluations done of
//! the budget, this process's rate and the time left.
//!
//! indicatif's own `{per_sec}` and `{eta}` count every step the bar was
//! moved by, so a resumed run's bar, set to the evaluations made before,
//! reported them as made in the first second. Here the rate counts only
//! what this process evaluated (`carry` moves the bar without counting),
//! and a stopped run's bar stays where it stopped instead of jumping to
//! the end as `finish` makes it.

use indicatif::{ProgressBar, ProgressState, ProgressStyle};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A progress bar with its own rate and ETA.
#[derive(Clone, Debug)]
pub struct Meter {
    bar: ProgressBar,
    /// Evaluations the bar was moved by that this process did not make.
    carried: Arc<AtomicU64>,
}

/// Evaluations per second made in `seconds`, of `position` shown with
/// `carried` of them made before.
pub fn rate(position: u64, carried: u64, seconds: f64) -> f64 {
    let made = position.saturating_sub(carried) as f64;
    if seconds > 0.0 { made / seconds } else { 0.0 }
}

/// The rate a bar's state shows, `carried` of its position made before.
fn state_rate(s: &ProgressState, carried: &AtomicU64) -> f64 {
    rate(
        s.pos(),
        carried.load(Ordering::Relaxed),
        s.elapsed().as_secs_f64(),
    )
}

/// Seconds left for `length − position` evaluations at `rate`, if known.
pub fn eta(position: u64, length: u64, rate: f64) -> Option<f64> {
    (rate > 0.0).then(|| length.saturating_sub(position) as f64 / rate)
}

impl Meter {
    /// A bar of `length` evaluations, `what` naming them ("evaluations",
    /// "evaluations of the grid").
    pub fn new(length: u64, what: &str) -> Meter {
        Self::with_bar(ProgressBar::new(length), what)
    }

    fn with_bar(bar: ProgressBar, what: &str) -> Meter {
        let carried = Arc::new(AtomicU64::new(0));
        let (for_rate, for_eta) = (carried.clone(), carried.clone());
        let style = ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what} ({{rate}}, ETA {{left}}) {{msg}}"
        ))
        .expect("a valid template")
        .progress_chars("=> ")
        .with_key(
            "rate",
            move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{:.1}/s", state_rate(s, &for_rate));
            },
        )
        .with_key(
            "left",
            move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let r = state_rate(s, &for_eta);
                let _ = match eta(s.pos(), s.len().unwrap_or(0), r) {
                    Some(left) => write!(w, "{}", clock(left)),
                    None => write!(w, "-"),
                };
            },
        );
        bar.set_style(style);
        Meter { bar, carried }
    }

    /// Moves the bar by `n` evaluations made before this process started.
    pub fn carry(&self, n: u64) {
        self.carried.fetch_add(n, Ordering::Relaxed);
        self.bar.inc(n);
    }

    /// Moves the bar by `n` evaluations made now.
    pub fn advance(&self, n: u64) {
        self.bar.inc(n);
    }

    pub fn set_message(&self, message: String) {
        self.bar.set_message(message);
    }

    /// Ends the bar: at the end when the work is done, where it is when it
    /// was stopped.
    pub fn end(&self, stopped: bool) {
        if stopped {
            self.bar.abandon();
        } else {
            self.bar.finish();
        }
    }
}

/// Seconds as h:mm:ss.
fn clock(seconds: f64) -> String {
    let s = seconds.round().max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A resumed run's rate counts only what it evaluated, and its ETA the
    /// rest at that rate.
    #[test]
    fn the_rate_counts_only_this_process_s_evaluations() {
        assert_eq!(rate(1000, 900, 10.0), 10.0);
        assert_eq!(rate(900, 900, 10.0), 0.0);
        assert_eq!(rate(5, 0, 0.0), 0.0);
        assert_eq!(eta(1000, 3000, 10.0), Some(200.0));
        assert_eq!(eta(1000, 3000, 0.0), None);
        assert_eq!(clock(3725.4), "1:02:05");
    }

    /// A stopped bar stays where it stopped (indicatif's `finish` moves it
    /// to the end: "3000/3000" after a Ctrl-C at 920); a finished one is at
    /// the end.
    #[test]
    fn a_stopped_bar_stays_where_it_stopped() {
        let meter = Meter::with_bar(
            ProgressBar::with_draw_target(Some(3000), indicatif::ProgressDrawTarget::hidden()),
            "evaluations",
        );
        meter.carry(900);
        meter.advance(20);
        meter.end(true);
        assert_eq!(meter.bar.position(), 920);
        // What a bar's own finish does.
        let raw =
            ProgressBar::with_draw_target(Some(3000), indicatif::ProgressDrawTarget::hidden());
        raw.set_position(920);
        raw.finish();
        assert_eq!(raw.position(), 3000);
        assert_eq!(meter.carried.load(Ordering::Relaxed), 900);
        let done = Meter::with_bar(
            ProgressBar::with_draw_target(Some(50), indicatif::ProgressDrawTarget::hidden()),
            "evaluations",
        );
        done.advance(50);
        done.end(false);
        assert_eq!(done.bar.position(), 50);
    }
}
