//! The simulated part's ground truth on its way out: a fixed-capacity
//! queue the backend fills as its part's events happen and robot-io drains
//! after the cycle's command is applied (published on `snap_truth`, off the
//! critical timing). No allocation after construction.

/// A first-in first-out queue of at most `N` values; a full queue drops
/// the newest value and counts it.
#[derive(Debug, Clone)]
pub struct FixedQueue<T, const N: usize> {
    buf: [T; N],
    head: usize,
    len: usize,
    dropped: u64,
}

impl<T: Copy + Default, const N: usize> Default for FixedQueue<T, N> {
    fn default() -> Self {
        Self {
            buf: [T::default(); N],
            head: 0,
            len: 0,
            dropped: 0,
        }
    }
}

impl<T: Copy + Default, const N: usize> FixedQueue<T, N> {
    /// Appends `v`; `false` (and counted) when the queue is full.
    pub fn push(&mut self, v: T) -> bool {
        if self.len == N {
            self.dropped += 1;
            return false;
        }
        self.buf[(self.head + self.len) % N] = v;
        self.len += 1;
        true
    }

    /// The oldest value, removed.
    pub fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let v = self.buf[self.head];
        self.head = (self.head + 1) % N;
        self.len -= 1;
        Some(v)
    }

    /// Values queued.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether none is queued.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Values dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_in_first_out_and_a_full_queue_drops_the_newest() {
        let mut q = FixedQueue::<u32, 3>::default();
        assert_eq!(q.pop(), None);
        for v in 1..=4 {
            q.push(v);
        }
        assert_eq!((q.len(), q.dropped()), (3, 1));
        assert_eq!(q.pop(), Some(1));
        q.push(5);
        let out: Vec<u32> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(out, [2, 3, 5]);
        assert!(q.is_empty());
    }
}
