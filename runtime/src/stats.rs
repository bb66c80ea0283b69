//! Fixed-size, allocation-free latency histograms.

use shared_types::Percentiles;

/// Bucket width of the fine range (ns).
const FINE_NS: u64 = 1_000;
/// Buckets of the fine range: 0..5 ms at 1 µs.
const FINE_BUCKETS: usize = 5_000;
/// Bucket width of the coarse range (ns).
const COARSE_NS: u64 = 100_000;
/// Buckets of the coarse range: 5..105 ms at 100 µs.
const COARSE_BUCKETS: usize = 1_000;
const FINE_END_NS: u64 = FINE_NS * FINE_BUCKETS as u64;

/// A histogram of durations: 1 µs resolution up to 5 ms, 100 µs up to
/// 105 ms, one overflow bucket above; the exact maximum is kept. Recording
/// is O(1) and never allocates, so it runs on the 250 Hz path.
#[derive(Clone)]
pub struct Histogram {
    buckets: Box<[u32]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Histogram({:?})", self.percentiles())
    }
}

impl Histogram {
    /// An empty histogram (the one allocation happens here, at start-up).
    pub fn new() -> Self {
        Self {
            buckets: vec![0; FINE_BUCKETS + COARSE_BUCKETS].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        let idx = if ns < FINE_END_NS {
            (ns / FINE_NS) as usize
        } else {
            let c = ((ns - FINE_END_NS) / COARSE_NS) as usize;
            if c >= COARSE_BUCKETS {
                self.overflow += 1;
                return;
            }
            FINE_BUCKETS + c
        };
        self.buckets[idx] = self.buckets[idx].saturating_add(1);
    }

    /// Number of recorded durations.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.buckets.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.max_ns = 0;
    }

    /// The value below which a fraction `q` (0..=1) of observations lie,
    /// reported as the upper edge of its bucket (never below the truth),
    /// capped at the exact maximum.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                let upper = if i < FINE_BUCKETS {
                    (i as u64 + 1) * FINE_NS
                } else {
                    FINE_END_NS + (i - FINE_BUCKETS) as u64 * COARSE_NS + COARSE_NS
                };
                return upper.min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50, p99, p99.9 and the maximum.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            count: self.count,
            p50_ns: self.quantile(0.50),
            p99_ns: self.quantile(0.99),
            p999_ns: self.quantile(0.999),
            max_ns: self.max_ns,
        }
    }

    /// Iterates over non-empty buckets as (lower edge ns, upper edge ns, count),
    /// the overflow bucket last with the maximum as its upper edge.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64, u64)> + '_ {
        let overflow = (self.overflow > 0).then_some((
            FINE_END_NS + COARSE_BUCKETS as u64 * COARSE_NS,
            self.max_ns,
            self.overflow,
        ));
        self.buckets
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, &c)| {
                let (lo, w) = if i < FINE_BUCKETS {
                    (i as u64 * FINE_NS, FINE_NS)
                } else {
                    (
                        FINE_END_NS + (i - FINE_BUCKETS) as u64 * COARSE_NS,
                        COARSE_NS,
                    )
                };
                (lo, lo + w, u64::from(c))
            })
            .chain(overflow)
    }
}

/// Bucket width of a [`FineHistogram`] (ns).
const SEGMENT_NS: u64 = 100;
/// Buckets of a [`FineHistogram`]: 0..500 µs at 100 ns.
const SEGMENT_BUCKETS: usize = 5_000;

/// A histogram of short durations (the segments of one hop): 100 ns
/// resolution up to 500 µs, one overflow bucket above, the exact maximum
/// and the exact sum (so its mean is exact). Recording is O(1) and never
/// allocates.
#[derive(Clone)]
pub struct FineHistogram {
    buckets: Box<[u32]>,
    overflow: u64,
    count: u64,
    sum_ns: u64,
    max_ns: u64,
}

impl Default for FineHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for FineHistogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "FineHistogram({:?})", self.segment())
    }
}

impl FineHistogram {
    /// An empty histogram (its one allocation).
    pub fn new() -> Self {
        Self {
            buckets: vec![0; SEGMENT_BUCKETS].into_boxed_slice(),
            overflow: 0,
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
        match self.buckets.get_mut((ns / SEGMENT_NS) as usize) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    /// The value below which a fraction `q` of observations lie: the upper
    /// edge of its bucket, capped at the exact maximum.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return ((i as u64 + 1) * SEGMENT_NS).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// Count, mean, p50, p99 and maximum.
    pub fn segment(&self) -> shared_types::Segment {
        shared_types::Segment {
            count: self.count,
            mean_ns: self.sum_ns.checked_div(self.count).unwrap_or(0),
            p50_ns: self.quantile(0.50),
            p99_ns: self.quantile(0.99),
            max_ns: self.max_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fine_histogram_has_100_ns_buckets_and_an_exact_mean() {
        let mut h = FineHistogram::new();
        for ns in [150u64, 250, 250, 950, 600_000] {
            h.record(ns);
        }
        let s = h.segment();
        assert_eq!(s.count, 5);
        assert_eq!(s.mean_ns, (150 + 250 + 250 + 950 + 600_000) / 5);
        assert_eq!(
            s.p50_ns, 300,
            "the third of five, 250 ns, in the 200..300 bucket"
        );
        assert_eq!(s.p99_ns, 600_000, "in the overflow: the exact maximum");
        assert_eq!(s.max_ns, 600_000);
        assert_eq!(
            FineHistogram::new().segment(),
            shared_types::Segment::default()
        );
    }

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000 - 500); // 0.5 µs .. 999.5 µs
        }
        let p = h.percentiles();
        assert_eq!(p.count, 1000);
        assert_eq!(p.p50_ns, 500_000);
        assert_eq!(p.p99_ns, 990_000);
        assert_eq!(p.p999_ns, 999_000);
        assert_eq!(p.max_ns, 999_500);
    }

    #[test]
    fn coarse_and_overflow_ranges() {
        let mut h = Histogram::new();
        h.record(7_250_000);
        assert_eq!(h.quantile(1.0), 7_250_000);
        h.record(2_000_000_000);
        assert_eq!(h.percentiles().max_ns, 2_000_000_000);
        assert_eq!(h.buckets().last().unwrap(), (105_000_000, 2_000_000_000, 1));
        h.clear();
        assert_eq!(h.percentiles(), Percentiles::default());
    }
}
