//! A terminal progress bar for any run.

use super::run::Observer;

/// Steps done of all, steps a second, the time left and the step's loss;
/// validations printed above the bar.
pub struct Progress {
    bar: indicatif::ProgressBar,
}

impl Progress {
    pub fn new(max_steps: usize) -> Self {
        let bar = indicatif::ProgressBar::new(max_steps as u64);
        let style = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} [{elapsed}<{eta}] {per_sec} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
        bar.set_style(style);
        Progress { bar }
    }

    /// A line above the bar.
    pub fn println(&self, line: impl AsRef<str>) {
        self.bar.println(line);
    }
}

impl<M> Observer<M> for Progress {
    fn step(&mut self, step: usize, _loss: f64, detail: &str) {
        if self.bar.position() == 0 && step > 1 {
            // A resumed run: the rate and time left count from here.
            self.bar.reset_eta();
        }
        self.bar.set_position(step as u64);
        self.bar.set_message(detail.to_string());
    }

    fn validated(&mut self, step: usize, summary: &str) {
        self.bar.println(format!("step {step}: {summary}"));
    }

    fn finished(&mut self) {
        self.bar.finish();
    }
}
