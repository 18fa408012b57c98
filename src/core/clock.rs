//! Δt from header stamps, and what to do when stamps misbehave.
//!
//! The clock never reads a wall clock: it sees only the stamps it is given, so a replay gives
//! exactly the decisions of the live run.

/// How the clock treats stamps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockPolicy {
    /// A forward step longer than this (seconds) is a gap: no motion is estimated across it and
    /// tracking is reported degraded.
    pub max_gap_s: f64,
    /// A backward step longer than this (seconds) is a time reset (bag loop, clock restart): the
    /// trajectory starts again. Shorter backward steps and repeated stamps are dropped.
    pub backward_reset_s: f64,
}

impl Default for ClockPolicy {
    fn default() -> Self {
        ClockPolicy { max_gap_s: 1.0, backward_reset_s: 1.0 }
    }
}

/// The clock's verdict on one stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockEvent {
    /// The first frame (or the first after a reset): it starts the trajectory.
    Start,
    /// A regular step of `dt_s` seconds since the previous accepted frame.
    Step {
        /// Seconds since the previous accepted frame.
        dt_s: f64,
    },
    /// A forward jump longer than the gap limit: the pose is held and tracking is degraded.
    Gap {
        /// Seconds since the previous accepted frame.
        dt_s: f64,
    },
    /// A stamp equal to or slightly before the previous one: the frame is dropped.
    NonMonotonic {
        /// Seconds since the previous accepted frame (≤ 0).
        dt_s: f64,
    },
    /// A large backward jump: the trajectory restarts at this frame.
    BackwardReset {
        /// Seconds since the previous accepted frame (< 0).
        dt_s: f64,
    },
}

/// Turns stamps into [`ClockEvent`]s.
#[derive(Debug, Clone)]
pub struct FrameClock {
    policy: ClockPolicy,
    last_stamp_ns: Option<i64>,
}

impl FrameClock {
    /// A clock that has seen no frame.
    pub fn new(policy: ClockPolicy) -> Self {
        FrameClock { policy, last_stamp_ns: None }
    }

    /// The policy in force.
    pub fn policy(&self) -> ClockPolicy {
        self.policy
    }

    /// Changes the policy (parameters changed at run time); the history is kept.
    pub fn set_policy(&mut self, policy: ClockPolicy) {
        self.policy = policy;
    }

    /// Forgets the history: the next stamp starts a new trajectory.
    pub fn reset(&mut self) {
        self.last_stamp_ns = None;
    }

    /// Classifies a stamp and, unless it is dropped, makes it the new reference.
    pub fn observe(&mut self, stamp_ns: i64) -> ClockEvent {
        let Some(last) = self.last_stamp_ns else {
            self.last_stamp_ns = Some(stamp_ns);
            return ClockEvent::Start;
        };
        let dt_s = (stamp_ns as i128 - last as i128) as f64 * 1e-9;
        if dt_s <= 0.0 {
            if -dt_s > self.policy.backward_reset_s {
                self.last_stamp_ns = Some(stamp_ns);
                return ClockEvent::BackwardReset { dt_s };
            }
            return ClockEvent::NonMonotonic { dt_s };
        }
        self.last_stamp_ns = Some(stamp_ns);
        if dt_s > self.policy.max_gap_s {
            ClockEvent::Gap { dt_s }
        } else {
            ClockEvent::Step { dt_s }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    #[test]
    fn classifies_every_kind_of_stamp() {
        let mut clock = FrameClock::new(ClockPolicy { max_gap_s: 0.5, backward_reset_s: 2.0 });
        assert_eq!(clock.observe(1000 * MS), ClockEvent::Start);
        assert_eq!(clock.observe(1100 * MS), ClockEvent::Step { dt_s: 0.1 });
        // Duplicate and slightly-late stamps are dropped and do not move the reference.
        assert_eq!(clock.observe(1100 * MS), ClockEvent::NonMonotonic { dt_s: 0.0 });
        assert!(matches!(clock.observe(1050 * MS), ClockEvent::NonMonotonic { .. }));
        assert_eq!(clock.observe(1200 * MS), ClockEvent::Step { dt_s: 0.1 });
        // An hour forward is a gap.
        let hour = 3_600_000 * MS;
        assert!(matches!(clock.observe(1200 * MS + hour), ClockEvent::Gap { dt_s } if (dt_s - 3600.0).abs() < 1e-9));
        // Back to the start of the bag: reset.
        assert!(matches!(clock.observe(1000 * MS), ClockEvent::BackwardReset { .. }));
        assert_eq!(clock.observe(1100 * MS), ClockEvent::Step { dt_s: 0.1 });
    }

    #[test]
    fn reset_starts_again() {
        let mut clock = FrameClock::new(ClockPolicy::default());
        clock.observe(5);
        clock.reset();
        assert_eq!(clock.observe(1), ClockEvent::Start);
    }
}
