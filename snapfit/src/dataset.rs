//! Recorded (or simulated) press episodes and the labelled windows of
//! Paper III cut from them.

use crate::model::{InputMode, Normalizer};
use crate::rnn::{MAX_CH, Vector};

/// One press: joint torques at 250 Hz and, if it snapped, the index of the
/// transient's peak (the label).
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Joints (channels) in use.
    pub n: usize,
    /// Joint torques, one sample per 4 ms.
    pub tau: Vec<Vector>,
    /// Index of the snap transient's peak, if the press snapped.
    pub snap: Option<usize>,
    /// What happened in it ("snap", "touch", ...), for reports.
    pub kind: String,
}

/// A window of raw torques with its label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabeledWindow {
    /// Raw torques, oldest first, T samples.
    pub raw: Vec<Vector>,
    /// Whether it is the positive window of a snap.
    pub positive: bool,
    /// Index of the episode it was cut from.
    pub episode: usize,
    /// Index of its first sample in the episode.
    pub start: usize,
}

/// Take every negative window an episode has (see [`windows`]).
pub const ALL: usize = usize::MAX;

/// Cuts the windows of Paper III: per snap one positive window, from
/// `n_pre` samples before the peak to `n_post` after (inclusive), and
/// negative windows from the part before it: the episode is tiled into
/// non-overlapping windows backwards from the positive one, and
/// `negatives_per_episode` of those tiles are taken, spread evenly over the
/// whole part (the nearest always), or all of them with [`ALL`]. An episode
/// without a snap is tiled from its end backwards.
pub fn windows(
    episodes: &[Episode],
    n_pre: usize,
    n_post: usize,
    negatives_per_episode: usize,
) -> Vec<LabeledWindow> {
    let t = n_pre + 1 + n_post;
    let mut out = Vec::new();
    for (e, ep) in episodes.iter().enumerate() {
        let cut = |start: usize, positive: bool| LabeledWindow {
            raw: ep.tau[start..start + t].to_vec(),
            positive,
            episode: e,
            start,
        };
        let negatives_end = match ep.snap {
            Some(peak) if peak >= n_pre && peak + n_post < ep.tau.len() => {
                out.push(cut(peak - n_pre, true));
                peak - n_pre
            }
            Some(_) => continue, // too close to an end for this window
            None => ep.tau.len(),
        };
        let tiles = negatives_end / t;
        let take = negatives_per_episode.min(tiles);
        for i in 0..take {
            // Tile `k` (0 = nearest) ends at negatives_end − k·t.
            let k = i * tiles / take;
            out.push(cut(negatives_end - (k + 1) * t, false));
        }
    }
    out
}

/// Splits episodes in two halves: the presses that snap alternate between
/// them (even → first, odd → second), and so do the ones that do not, so
/// both halves see every kind of press and a snap each as soon as there are
/// two.
pub fn split_halves(episodes: &[Episode]) -> (Vec<Episode>, Vec<Episode>) {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut counts = [0usize; 2];
    for e in episodes {
        let c = &mut counts[usize::from(e.snap.is_some())];
        if *c % 2 == 0 {
            a.push(e.clone());
        } else {
            b.push(e.clone());
        }
        *c += 1;
    }
    (a, b)
}

/// The input transform fitted to a training set: for
/// [`InputMode::Standardized`] the mean and spread of all samples; for
/// [`InputMode::WindowRelative`] the spread of the samples relative to each
/// window's first, positives and negatives weighted equally (so the rare
/// snaps set the scale as much as the many quiet windows).
pub fn fit_normalizer(mode: InputMode, n: usize, set: &[LabeledWindow]) -> Normalizer {
    let mut offset = [0.0; MAX_CH];
    let mut scale = [1.0; MAX_CH];
    match mode {
        InputMode::Standardized => {
            let count = set.iter().map(|w| w.raw.len()).sum::<usize>().max(1) as f64;
            for j in 0..n {
                let mean = set.iter().flat_map(|w| &w.raw).map(|x| x[j]).sum::<f64>() / count;
                let var = set
                    .iter()
                    .flat_map(|w| &w.raw)
                    .map(|x| (x[j] - mean).powi(2))
                    .sum::<f64>()
                    / count;
                offset[j] = mean;
                scale[j] = var.sqrt().max(1e-3);
            }
        }
        InputMode::WindowRelative => {
            for j in 0..n {
                let mut ms = [0.0; 2];
                let mut counts = [0usize; 2];
                for w in set {
                    let c = usize::from(w.positive);
                    for x in &w.raw {
                        ms[c] += (x[j] - w.raw[0][j]).powi(2);
                        counts[c] += 1;
                    }
                }
                let mean_sq: Vec<f64> = (0..2)
                    .filter(|&c| counts[c] > 0)
                    .map(|c| ms[c] / counts[c] as f64)
                    .collect();
                let m = mean_sq.iter().sum::<f64>() / mean_sq.len().max(1) as f64;
                scale[j] = m.sqrt().max(1e-3);
            }
        }
    }
    Normalizer {
        mode,
        offset,
        scale,
    }
}

/// First line of a presses file.
pub const CSV_MAGIC: &str = "# snapcell presses v1";

/// Writes presses as CSV: a magic line, a header `episode,snap,tau0,..`,
/// then one row per sample; `snap` is 1 on the labelled peak of a snap.
pub fn to_csv(episodes: &[Episode]) -> String {
    let n = episodes.first().map_or(MAX_CH, |e| e.n);
    let mut s = String::new();
    s.push_str(CSV_MAGIC);
    s.push_str("\nepisode,snap");
    for j in 0..n {
        s.push_str(&format!(",tau{j}"));
    }
    s.push('\n');
    for (e, ep) in episodes.iter().enumerate() {
        for (k, tau) in ep.tau.iter().enumerate() {
            s.push_str(&format!("{e},{}", u8::from(ep.snap == Some(k))));
            for x in &tau[..n] {
                s.push_str(&format!(",{x}"));
            }
            s.push('\n');
        }
    }
    s
}

/// Reads presses written by [`to_csv`] (or recorded and labelled by hand).
/// Every error names the line and the column.
pub fn from_csv(text: &str) -> Result<Vec<Episode>, String> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    match lines.next() {
        Some((_, l)) if l.trim() == CSV_MAGIC => {}
        _ => return Err(format!("line 1: expected '{CSV_MAGIC}'")),
    }
    let (_, header) = lines.next().ok_or("line 2: no header")?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let n = cols.len().saturating_sub(2);
    let expected: Vec<String> = ["episode".to_string(), "snap".to_string()]
        .into_iter()
        .chain((0..n).map(|j| format!("tau{j}")))
        .collect();
    if !(1..=MAX_CH).contains(&n) || cols != expected {
        return Err(format!(
            "line 2: header '{header}': expected episode,snap,tau0,... with 1 to {MAX_CH} torque columns"
        ));
    }
    let mut out: Vec<Episode> = Vec::new();
    let mut current: Option<u64> = None;
    for (line, l) in lines {
        if l.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != cols.len() {
            return Err(format!(
                "line {line}: {} fields, expected {}",
                fields.len(),
                cols.len()
            ));
        }
        let episode: u64 = fields[0].parse().map_err(|_| {
            format!(
                "line {line}, column episode: '{}' is not a number",
                fields[0]
            )
        })?;
        let snap = match fields[1] {
            "0" => false,
            "1" => true,
            other => return Err(format!("line {line}, column snap: '{other}' is not 0 or 1")),
        };
        let mut tau = [0.0; MAX_CH];
        for j in 0..n {
            let v: f64 = fields[2 + j].parse().map_err(|_| {
                format!(
                    "line {line}, column tau{j}: '{}' is not a number",
                    fields[2 + j]
                )
            })?;
            if !v.is_finite() {
                return Err(format!("line {line}, column tau{j}: {v} is not finite"));
            }
            tau[j] = v;
        }
        if current != Some(episode) {
            if current.is_some_and(|c| episode < c) {
                return Err(format!(
                    "line {line}: episode {episode} after episode {}; rows of an episode must be together, in order",
                    current.unwrap_or(0)
                ));
            }
            current = Some(episode);
            out.push(Episode {
                n,
                tau: Vec::new(),
                snap: None,
                kind: format!("episode {episode}"),
            });
        }
        let ep = out.last_mut().expect("pushed above");
        if snap {
            if let Some(first) = ep.snap {
                return Err(format!(
                    "line {line}: episode {episode} has a second snap (the first is its sample {first})"
                ));
            }
            ep.snap = Some(ep.tau.len());
        }
        ep.tau.push(tau);
    }
    if out.is_empty() {
        return Err("no samples".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(len: usize, snap: Option<usize>) -> Episode {
        Episode {
            n: 7,
            tau: (0..len).map(|k| [k as f64; MAX_CH]).collect(),
            snap,
            kind: "test".into(),
        }
    }

    #[test]
    fn windows_are_cut_as_in_the_paper() {
        let eps = [ramp(100, Some(60)), ramp(40, None), ramp(100, Some(2))];
        let w = windows(&eps, 5, 3, 4);
        // Episode 0: positive 55..=63; 6 tiles before it (46..55, 37..46,
        // ..., 1..10), of which 4 spread evenly: tiles 0, 1, 3, 4.
        assert!(w[0].positive);
        assert_eq!((w[0].start, w[0].raw.len()), (55, 9));
        assert_eq!(
            w[0].raw[5][0], 60.0,
            "the peak is sample n_pre of the window"
        );
        let starts: Vec<usize> = w[1..5].iter().map(|x| x.start).collect();
        assert_eq!(starts, [46, 37, 19, 10]);
        assert!(w[1..5].iter().all(|x| !x.positive && x.episode == 0));
        // Episode 1 (no snap): from its end backwards, never overlapping;
        // it has exactly 4 tiles.
        let starts: Vec<usize> = w[5..].iter().map(|x| x.start).collect();
        assert_eq!(starts, [31, 22, 13, 4]);
        let all = windows(&eps, 5, 3, ALL);
        assert_eq!(all.len(), 1 + 6 + 4);
        // Episode 2: the peak is too close to the start for n_pre = 5.
        assert!(w.iter().all(|x| x.episode != 2));
    }

    #[test]
    fn presses_survive_their_csv_and_bad_files_name_line_and_column() {
        let mut a = ramp(5, Some(3));
        a.tau[1][2] = -0.125;
        let eps = vec![a, ramp(4, None)];
        let back = from_csv(&to_csv(&eps)).unwrap();
        assert_eq!(back.len(), 2);
        for (x, y) in back.iter().zip(&eps) {
            assert_eq!((x.n, &x.tau, x.snap), (y.n, &y.tau, y.snap));
        }
        let good = to_csv(&eps);
        let bad = |from: &str, to: &str| from_csv(&good.replacen(from, to, 1)).unwrap_err();
        assert!(bad("# snapcell presses v1", "x").starts_with("line 1"));
        assert!(bad("tau6", "tau9").starts_with("line 2: header"));
        let e = bad("\n0,0,1,1", "\n0,0,1,x");
        assert_eq!(e, "line 4, column tau1: 'x' is not a number");
        let e = bad("\n0,0,1,1", "\n0,2,1,1");
        assert_eq!(e, "line 4, column snap: '2' is not 0 or 1");
        let e = bad("\n0,0,1,1", "\n0,1,1,1");
        assert!(e.contains("episode 0 has a second snap"), "{e}");
        let e = bad("\n0,0,1,1", "\n0,0,1,NaN");
        assert!(e.starts_with("line 4, column tau1"), "{e}");
        let e = bad("\n1,0,0", "\n1,0");
        assert!(e.contains("fields, expected 9"), "{e}");
        let e = from_csv(&(good.clone() + "0,0,1,1,1,1,1,1,1\n")).unwrap_err();
        assert!(e.contains("episode 0 after episode 1"), "{e}");
    }

    #[test]
    fn halves_alternate() {
        let eps: Vec<Episode> = (0..5).map(|k| ramp(10 + k, None)).collect();
        let (a, b) = split_halves(&eps);
        assert_eq!(
            a.iter().map(|e| e.tau.len()).collect::<Vec<_>>(),
            [10, 12, 14]
        );
        assert_eq!(b.iter().map(|e| e.tau.len()).collect::<Vec<_>>(), [11, 13]);
    }

    #[test]
    fn normalizers_fit_their_set() {
        let set = vec![
            LabeledWindow {
                raw: vec![[1.0; MAX_CH], [3.0; MAX_CH]],
                positive: true,
                episode: 0,
                start: 0,
            },
            LabeledWindow {
                raw: vec![[1.0; MAX_CH], [1.0; MAX_CH]],
                positive: false,
                episode: 0,
                start: 2,
            },
        ];
        let s = fit_normalizer(InputMode::Standardized, 7, &set);
        assert_eq!(s.offset[0], 1.5);
        assert!((s.scale[0] - 0.75f64.sqrt()).abs() < 1e-12);
        let r = fit_normalizer(InputMode::WindowRelative, 7, &set);
        // Positives: mean of (0², 2²) = 2; negatives: 0 → (2 + 0) / 2 = 1.
        assert_eq!(r.scale[0], 1.0);
        assert_eq!(r.offset, [0.0; MAX_CH]);
    }
}
