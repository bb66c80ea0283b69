//! logger: records every topic and counts what it receives and drops.
//!
//! The counts are exact: a gap in a topic's sequence numbers is a drop.
//! With `logger.directory` it records every sample to MCAP
//! ([`mcap_log`]).

pub mod mcap_log;
pub mod program;
pub mod writer;

/// Counts samples of one topic and the gaps in its sequence numbers.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SeqCounter {
    /// Samples received.
    pub received: u64,
    /// Samples missing between received ones.
    pub dropped: u64,
    last: Option<u64>,
}

impl SeqCounter {
    /// Records a sample with sequence number `seq`. A sequence that goes
    /// back (a restarted publisher) starts a new run, not a drop.
    pub fn record(&mut self, seq: u64) {
        self.received += 1;
        if let Some(last) = self.last
            && seq > last + 1
        {
            self.dropped += seq - last - 1;
        }
        self.last = Some(seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_gaps_as_drops_and_restarts_as_new_runs() {
        let mut c = SeqCounter::default();
        for s in [1, 2, 3, 6, 7, 1, 2] {
            c.record(s);
        }
        assert_eq!(c.received, 7);
        assert_eq!(c.dropped, 2);
    }
}
