//! A fixed-capacity UTF-8 string that can live in shared memory.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

/// A string of at most `N` bytes stored inline (`#[repr(C)]`, no heap).
///
/// Text longer than the capacity is cut at a character boundary; the cut is
/// visible through [`FixedStr::was_truncated`].
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct FixedStr<const N: usize> {
    len: u32,
    truncated: u32,
    bytes: [u8; N],
}

impl<const N: usize> FixedStr<N> {
    /// The empty string.
    pub const fn empty() -> Self {
        Self {
            len: 0,
            truncated: 0,
            bytes: [0; N],
        }
    }

    /// Copies `s`, cutting it at the last character boundary that fits.
    pub fn new(s: &str) -> Self {
        let mut out = Self::empty();
        out.set(s);
        out
    }

    /// Replaces the content with `s` (cut to capacity at a character boundary).
    pub fn set(&mut self, s: &str) {
        let mut end = s.len().min(N);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        self.bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        self.bytes[end..].fill(0);
        self.len = end as u32;
        self.truncated = u32::from(end < s.len());
    }

    /// The stored text. Bytes that are not valid UTF-8 (a corrupted sample)
    /// yield the longest valid prefix, never a panic.
    pub fn as_str(&self) -> &str {
        let len = (self.len as usize).min(N);
        match core::str::from_utf8(&self.bytes[..len]) {
            Ok(s) => s,
            Err(e) => {
                // SAFETY-free fallback: the prefix up to the error is valid UTF-8.
                core::str::from_utf8(&self.bytes[..e.valid_up_to()]).unwrap_or("")
            }
        }
    }

    /// Empties the string.
    pub fn clear(&mut self) {
        self.bytes.fill(0);
        self.len = 0;
        self.truncated = 0;
    }

    /// Appends `s`, cut at the last character boundary that fits.
    pub fn push_str(&mut self, s: &str) {
        let start = (self.len as usize).min(N);
        let mut take = s.len().min(N - start);
        while !s.is_char_boundary(take) {
            take -= 1;
        }
        self.bytes[start..start + take].copy_from_slice(&s.as_bytes()[..take]);
        self.len = (start + take) as u32;
        if take < s.len() {
            self.truncated = 1;
        }
    }

    /// Whether the last [`FixedStr::set`] had to cut its input.
    pub fn was_truncated(&self) -> bool {
        self.truncated != 0
    }

    /// Whether the string is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The capacity in bytes.
    pub const fn capacity() -> usize {
        N
    }
}

impl<const N: usize> Default for FixedStr<N> {
    fn default() -> Self {
        Self::empty()
    }
}

impl<const N: usize> fmt::Debug for FixedStr<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl<const N: usize> fmt::Display for FixedStr<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Formatting into a `FixedStr` never allocates; what does not fit is cut.
impl<const N: usize> fmt::Write for FixedStr<N> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.push_str(s);
        Ok(())
    }
}

impl<const N: usize> From<&str> for FixedStr<N> {
    fn from(s: &str) -> Self {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation_at_char_boundary() {
        let s: FixedStr<8> = FixedStr::new("robot-io");
        assert_eq!(s.as_str(), "robot-io");
        assert!(!s.was_truncated());
        let t: FixedStr<4> = FixedStr::new("aéé"); // 1 + 2 + 2 bytes
        assert_eq!(t.as_str(), "aé");
        assert!(t.was_truncated());
    }

    #[test]
    fn formatting_appends_and_cuts() {
        use core::fmt::Write;
        let mut s: FixedStr<8> = FixedStr::new("ab");
        let tail = "xyzw";
        write!(s, "{}-{tail}", 12).unwrap();
        assert_eq!(s.as_str(), "ab12-xyz");
        assert!(s.was_truncated());
        s.clear();
        assert!(s.is_empty() && !s.was_truncated());
    }

    #[test]
    fn corrupted_bytes_never_panic() {
        let mut s: FixedStr<4> = FixedStr::new("ab");
        s.len = 400;
        s.bytes = [b'a', 0xff, b'b', b'c'];
        assert_eq!(s.as_str(), "a");
    }
}
