//! Classification results: the confusion counts and F₁ of Paper III.

use serde::{Deserialize, Serialize};

/// True/false positives and negatives of a test.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Snaps classified as snaps.
    pub tp: u64,
    /// Non-snaps classified as non-snaps.
    pub tn: u64,
    /// Non-snaps classified as snaps.
    pub fp: u64,
    /// Snaps missed.
    pub fn_: u64,
}

impl Confusion {
    /// Counts one decision against its truth.
    pub fn add(&mut self, truth: bool, decided: bool) {
        match (truth, decided) {
            (true, true) => self.tp += 1,
            (false, false) => self.tn += 1,
            (false, true) => self.fp += 1,
            (true, false) => self.fn_ += 1,
        }
    }

    /// Precision P = TP / (TP + FP) (0 when nothing was called a snap).
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// Recall R = TP / (TP + FN) (0 when there were no snaps).
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// F₁ = 2PR / (P + R) (0 when P + R = 0).
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// "TP TN FP FN F1", the columns of the paper's table.
    pub fn row(&self) -> String {
        format!(
            "{} {} {} {} {:.2}",
            self.tp,
            self.tn,
            self.fp,
            self.fn_,
            self.f1()
        )
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_the_rows_of_the_papers_table() {
        // (n_pre, n_post) = (1, 1): 20 500 0 5 → P 1, R .80, F1 .89.
        let c = Confusion {
            tp: 20,
            tn: 500,
            fp: 0,
            fn_: 5,
        };
        assert_eq!(c.precision(), 1.0);
        assert!((c.recall() - 0.8).abs() < 1e-12);
        assert_eq!(c.row(), "20 500 0 5 0.89");
        // (3, 3): 23 498 2 2 → .92 .92 .92.
        let c = Confusion {
            tp: 23,
            tn: 498,
            fp: 2,
            fn_: 2,
        };
        assert!((c.f1() - 0.92).abs() < 1e-12);
        let perfect = Confusion {
            tp: 25,
            tn: 2500,
            fp: 0,
            fn_: 0,
        };
        assert_eq!(perfect.f1(), 1.0);
        assert_eq!(Confusion::default().f1(), 0.0);
        let mut c = Confusion::default();
        c.add(true, true);
        c.add(false, true);
        c.add(true, false);
        c.add(false, false);
        assert_eq!(
            c,
            Confusion {
                tp: 1,
                tn: 1,
                fp: 1,
                fn_: 1
            }
        );
    }
}
