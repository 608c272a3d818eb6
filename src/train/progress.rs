//! The training progress display: an indicatif bar on a terminal (step, losses, steps/s, ETA),
//! plain lines on stderr otherwise (a `nohup` log stays readable).

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// Progress of a run over steps `0..total`.
pub struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
}

/// What one progress update shows.
pub struct ProgressLine<'a> {
    /// Steps completed.
    pub steps_done: u64,
    /// Training stage.
    pub stage: u8,
    /// Loss terms (name, value).
    pub losses: &'a [(String, f64)],
    /// Recent steps per second.
    pub steps_per_s: f64,
    /// Share of recent steps that waited for data.
    pub data_waited_fraction: f64,
}

impl Progress {
    /// A display for `total` steps, `done` of them already completed (resume). `quiet` shows
    /// nothing at all.
    pub fn new(total: u64, done: u64, quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let style = ProgressStyle::with_template(
                "{spinner} step {pos}/{len} [{bar:25.cyan/blue}] {msg}",
            )
            .expect("static template")
            .progress_chars("=> ");
            let bar = ProgressBar::new(total)
                .with_style(style)
                .with_position(done);
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        Self { bar, total }
    }

    /// Whether a terminal bar is drawn (otherwise [`Progress::update`] prints plain lines,
    /// unless quiet).
    pub fn is_terminal(&self) -> bool {
        self.bar.is_some()
    }

    /// Shows a new state. Without a terminal, prints one line to stderr.
    pub fn update(&self, line: &ProgressLine<'_>, quiet: bool) {
        let text = format_line(line, self.total);
        match &self.bar {
            Some(bar) => {
                bar.set_position(line.steps_done);
                bar.set_message(text);
            }
            None if !quiet => eprintln!("step {}/{} {text}", line.steps_done, self.total),
            None => {}
        }
    }

    /// Prints a message above the bar (or as a plain line).
    pub fn println(&self, message: &str) {
        match &self.bar {
            Some(bar) => bar.println(message),
            None => eprintln!("{message}"),
        }
    }

    /// Ends the display.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// The message part of a progress line: stage, losses, steps/s, data wait and ETA.
pub fn format_line(line: &ProgressLine<'_>, total: u64) -> String {
    let losses: Vec<String> = line
        .losses
        .iter()
        .map(|(name, v)| format!("{name} {}", format_value(*v)))
        .collect();
    let remaining = total.saturating_sub(line.steps_done);
    let eta = if line.steps_per_s > 0.0 {
        format_duration(remaining as f64 / line.steps_per_s)
    } else {
        "?".into()
    };
    format!(
        "stage {} | {} | {:.2} steps/s | data wait {:.0}% | ETA {eta}",
        line.stage,
        losses.join(" "),
        line.steps_per_s,
        100.0 * line.data_waited_fraction
    )
}

fn format_value(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.4}")
    }
}

/// `3725.0` → `"1h02m"`, `75.0` → `"1m15s"`, `9.0` → `"9s"`.
pub fn format_duration(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        return "?".into();
    }
    let s = seconds.round() as u64;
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
    fn line_shows_losses_rate_wait_and_eta() {
        let losses = vec![("total".to_string(), 12.345), ("jsd".to_string(), 0.01234)];
        let line = ProgressLine {
            steps_done: 100,
            stage: 2,
            losses: &losses,
            steps_per_s: 0.5,
            data_waited_fraction: 0.25,
        };
        let text = format_line(&line, 1900);
        assert_eq!(
            text,
            "stage 2 | total 12.35 jsd 0.0123 | 0.50 steps/s | data wait 25% | ETA 1h00m"
        );
        let stalled = ProgressLine {
            steps_per_s: 0.0,
            ..line
        };
        assert!(format_line(&stalled, 1900).ends_with("ETA ?"));
    }

    #[test]
    fn durations_format_compactly() {
        assert_eq!(format_duration(3725.0), "1h02m");
        assert_eq!(format_duration(75.0), "1m15s");
        assert_eq!(format_duration(9.4), "9s");
        assert_eq!(format_duration(f64::NAN), "?");
    }
}
