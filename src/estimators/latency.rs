//! How long an estimator's stages take: the recent wall-clock durations of each named stage and
//! their median and 99th percentile, which the estimators report among their diagnostics (so in
//! `/diagnostics` and in the offline run's summary).

use std::time::Duration;

/// Durations kept per stage: the percentiles are of the most recent this many.
const KEPT: usize = 1000;

/// The recent durations of named stages.
#[derive(Debug, Clone, Default)]
pub struct StageLatency {
    /// Each stage's name and its recent durations, milliseconds, as a ring ([`KEPT`] at most;
    /// the next to replace is at the count modulo its length).
    stages: Vec<Stage>,
}

#[derive(Debug, Clone)]
struct Stage {
    name: &'static str,
    ms: Vec<f64>,
    recorded: usize,
}

impl StageLatency {
    /// Records that `stage` took `took` once.
    pub fn record(&mut self, stage: &'static str, took: Duration) {
        let index = match self.stages.iter().position(|s| s.name == stage) {
            Some(i) => i,
            None => {
                self.stages.push(Stage { name: stage, ms: Vec::new(), recorded: 0 });
                self.stages.len() - 1
            }
        };
        let s = &mut self.stages[index];
        let ms = took.as_secs_f64() * 1e3;
        if s.ms.len() < KEPT {
            s.ms.push(ms);
        } else {
            s.ms[s.recorded % KEPT] = ms;
        }
        s.recorded += 1;
    }

    /// The `q` quantile (0..1, nearest rank) of `stage`'s recent durations, milliseconds; `None`
    /// before it was recorded.
    pub fn quantile_ms(&self, stage: &str, q: f64) -> Option<f64> {
        let s = self.stages.iter().find(|s| s.name == stage)?;
        let mut sorted = s.ms.clone();
        sorted.sort_by(f64::total_cmp);
        let rank = ((sorted.len() as f64 - 1.0) * q.clamp(0.0, 1.0)).round() as usize;
        sorted.get(rank).copied()
    }

    /// Each stage's median and 99th percentile, in the order first recorded: "tracking 8.1 /
    /// 12.4 ms, ... (p50 / p99 ...)"; `None` before anything was recorded.
    pub fn describe(&self) -> Option<String> {
        if self.stages.is_empty() {
            return None;
        }
        let parts: Vec<String> = self
            .stages
            .iter()
            .filter_map(|s| {
                let (p50, p99) = (self.quantile_ms(s.name, 0.5)?, self.quantile_ms(s.name, 0.99)?);
                Some(format!("{} {p50:.1} / {p99:.1} ms", s.name))
            })
            .collect();
        Some(format!("{} (p50 / p99 of each stage's last {KEPT} runs at most)", parts.join(", ")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_percentiles_are_of_the_recent_durations_of_each_stage() {
        let mut latency = StageLatency::default();
        assert_eq!(latency.describe(), None);
        assert_eq!(latency.quantile_ms("solve", 0.5), None);
        for ms in 1..=100 {
            latency.record("solve", Duration::from_millis(ms));
            latency.record("tracking", Duration::from_millis(2 * ms));
        }
        assert_eq!(latency.quantile_ms("solve", 0.5), Some(51.0));
        assert_eq!(latency.quantile_ms("solve", 0.99), Some(99.0));
        assert_eq!(latency.quantile_ms("tracking", 0.5), Some(102.0));
        let text = latency.describe().expect("recorded");
        assert!(text.starts_with("solve 51.0 / 99.0 ms, tracking 102.0 / 198.0 ms"), "{text}");
        // Past the ring's length only the most recent count: a slow start is forgotten.
        for _ in 0..KEPT {
            latency.record("solve", Duration::from_millis(5));
        }
        assert_eq!(latency.quantile_ms("solve", 0.99), Some(5.0));
    }
}
