//! A trained snap-fit detector: window shape, input normalisation and RNN
//! weights, and its file (TOML, human-readable, checked field by field).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::rnn::{MAX_CH, Matrix, Vector, Weights};

/// The `format` every model file starts with.
pub const FORMAT: &str = "snapcell-snapfit-rnn";
/// The file version this build reads and writes.
pub const VERSION: u32 = 1;
/// Largest n_pre and n_post (the paper's search stops at 30).
pub const MAX_SIDE: usize = 30;
/// Smallest input scale a model may have (a smaller one turns noise into
/// infinities).
pub const MIN_SCALE: f64 = 1e-6;
/// Longest window: n_pre + 1 + n_post.
pub const MAX_WINDOW: usize = 2 * MAX_SIDE + 1;

/// What the network is fed for each sample of a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputMode {
    /// (τ − offset) / scale with a fixed offset: the paper's raw torques,
    /// standardised by the training set's mean and spread.
    Standardized,
    /// (τ − τ_first) / scale: each window relative to its own first sample,
    /// which removes the gravity load of the pose (the paper's suggested
    /// remedy for other arm configurations).
    WindowRelative,
}

/// The input transform of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    /// How the offset is chosen.
    pub mode: InputMode,
    /// Fixed offset per channel (used by [`InputMode::Standardized`]).
    pub offset: Vector,
    /// Scale per channel (> 0).
    pub scale: Vector,
}

impl Normalizer {
    /// Normalises `window` (raw torques, oldest first) into `out`.
    pub fn apply(&self, n: usize, window: impl IntoIterator<Item = Vector>, out: &mut [Vector]) {
        let mut base = self.offset;
        for (t, tau) in window.into_iter().enumerate() {
            if t == 0 && self.mode == InputMode::WindowRelative {
                base = tau;
            }
            let mut x = [0.0; MAX_CH];
            for j in 0..n {
                x[j] = (tau[j] - base[j]) / self.scale[j];
            }
            out[t] = x;
        }
    }
}

/// A trained detector.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Samples before the newest-but-n_post sample (the paper's n_pre).
    pub n_pre: usize,
    /// Samples after it (n_post): the detection delay in samples.
    pub n_post: usize,
    /// Decision threshold on ŷ₁ (0.5 in the paper).
    pub threshold: f64,
    /// Sample rate of the torques it was trained on (Hz): a window of T
    /// samples means T / rate_hz seconds, so it fits only a cell at that rate.
    pub rate_hz: u32,
    /// Input transform.
    pub input: Normalizer,
    /// Network parameters (their `n` is the channel count).
    pub weights: Weights,
    /// Where the model came from (free text fields, kept in the file).
    pub provenance: Provenance,
}

/// How a model was made; written into the file for the record.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// What produced it (e.g. "snapcell train 0.1.0").
    #[serde(default)]
    pub created_by: String,
    /// Data it was trained on.
    #[serde(default)]
    pub data: String,
    /// Training seed.
    #[serde(default)]
    pub seed: u64,
    /// Negative-to-positive ratio r of the training set.
    #[serde(default)]
    pub r: f64,
    /// Epochs of Adam.
    #[serde(default)]
    pub epochs: usize,
    /// Test-set result as "TP TN FP FN F1".
    #[serde(default)]
    pub test: String,
}

impl Model {
    /// Window length T = n_pre + 1 + n_post.
    pub fn window(&self) -> usize {
        self.n_pre + 1 + self.n_post
    }

    /// Number of channels (joints).
    pub fn channels(&self) -> usize {
        self.weights.n
    }

    /// ŷ₁ for a window of raw torques (oldest first, exactly `window()`
    /// samples; fewer is a caller's bug, checked in debug builds).
    /// Allocation-free.
    pub fn probability(&self, raw: impl IntoIterator<Item = Vector>) -> f64 {
        let mut xs = [[0.0; MAX_CH]; MAX_WINDOW];
        let t = self.window();
        let mut count = 0;
        let raw = raw.into_iter().take(t).inspect(|_| count += 1);
        self.input.apply(self.weights.n, raw, &mut xs[..t]);
        debug_assert_eq!(count, t, "a window of {t} samples");
        self.weights.probability(&xs[..t])
    }

    /// Reads and checks a model file; every error names the file and the
    /// field.
    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError {
            path: path.to_owned(),
            what: format!("cannot read: {e}"),
        })?;
        Self::parse(&text).map_err(|what| ModelError {
            path: path.to_owned(),
            what,
        })
    }

    /// Parses and checks the text of a model file.
    pub fn parse(text: &str) -> Result<Model, String> {
        let f: ModelFile = toml::from_str(text).map_err(|e| e.to_string().trim().to_owned())?;
        f.check()
    }

    /// The model as the text of a model file.
    pub fn to_toml(&self) -> String {
        let n = self.weights.n;
        let mat = |m: &Matrix| m[..n].iter().map(|r| r[..n].to_vec()).collect();
        let f = ModelFile {
            format: FORMAT.into(),
            version: VERSION,
            channels: n,
            n_pre: self.n_pre,
            n_post: self.n_post,
            threshold: self.threshold,
            rate_hz: self.rate_hz,
            input: self.input.mode,
            offset: self.input.offset[..n].to_vec(),
            scale: self.input.scale[..n].to_vec(),
            weights: WeightsFile {
                u: mat(&self.weights.u),
                w: mat(&self.weights.w),
                b: self.weights.b[..n].to_vec(),
                v: self.weights.v.iter().map(|r| r[..n].to_vec()).collect(),
                c: self.weights.c.to_vec(),
            },
            provenance: self.provenance.clone(),
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# snap-fit detector (Paper III RNN): T = {} samples, ŷ₁ > {} is a snap",
            self.window(),
            self.threshold
        );
        s + &toml::to_string(&f).expect("a model serialises")
    }

    /// Writes the model file atomically: a temporary file beside `path`,
    /// synced, then renamed over it, so a reader never sees half a model.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let err = |what: String| ModelError {
            path: path.to_owned(),
            what,
        };
        // Beside the target (same file system), unique to this process.
        let tmp = path.with_extension(format!("toml.{}.tmp", std::process::id()));
        let written = std::fs::File::create(&tmp)
            .and_then(|mut f| {
                f.write_all(self.to_toml().as_bytes())?;
                f.sync_all()
            })
            .map_err(|e| err(format!("cannot write {}: {e}", tmp.display())));
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        if let Err(e) = std::fs::rename(&tmp, path) {
            let _ = std::fs::remove_file(&tmp);
            return Err(err(format!("cannot rename into place: {e}")));
        }
        // The rename itself survives a power cut once the folder is synced.
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            let _ = std::fs::File::open(dir).and_then(|d| d.sync_all());
        }
        Ok(())
    }
}

/// A model file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model file {}: {what}", path.display())]
pub struct ModelError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong, naming the field.
    pub what: String,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    channels: usize,
    n_pre: usize,
    n_post: usize,
    threshold: f64,
    rate_hz: u32,
    input: InputMode,
    offset: Vec<f64>,
    scale: Vec<f64>,
    weights: WeightsFile,
    #[serde(default)]
    provenance: Provenance,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    #[serde(rename = "U")]
    u: Vec<Vec<f64>>,
    #[serde(rename = "W")]
    w: Vec<Vec<f64>>,
    b: Vec<f64>,
    #[serde(rename = "V")]
    v: Vec<Vec<f64>>,
    c: Vec<f64>,
}

fn vector(name: &str, v: &[f64], len: usize) -> Result<Vector, String> {
    if v.len() != len {
        return Err(format!("{name} has {} values, expected {len}", v.len()));
    }
    let mut out = [0.0; MAX_CH];
    for (i, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(format!("{name}[{i}] is {x}, not a finite number"));
        }
        out[i] = x;
    }
    Ok(out)
}

fn rows(name: &str, m: &[Vec<f64>], n_rows: usize, n_cols: usize) -> Result<Vec<Vector>, String> {
    if m.len() != n_rows {
        return Err(format!("{name} has {} rows, expected {n_rows}", m.len()));
    }
    m.iter()
        .enumerate()
        .map(|(i, r)| vector(&format!("{name}[{i}]"), r, n_cols))
        .collect()
}

impl ModelFile {
    fn check(self) -> Result<Model, String> {
        if self.format != FORMAT {
            return Err(format!(
                "format is \"{}\", expected \"{FORMAT}\"",
                self.format
            ));
        }
        if self.version != VERSION {
            return Err(format!(
                "version {} is not supported (this build reads version {VERSION})",
                self.version
            ));
        }
        let n = self.channels;
        if !(1..=MAX_CH).contains(&n) {
            return Err(format!("channels = {n}, expected 1..={MAX_CH}"));
        }
        for (name, v) in [("n_pre", self.n_pre), ("n_post", self.n_post)] {
            if v > MAX_SIDE {
                return Err(format!("{name} = {v}, expected 0..={MAX_SIDE}"));
            }
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(format!(
                "threshold = {}, expected a probability in (0, 1)",
                self.threshold
            ));
        }
        if !(1..=2000).contains(&self.rate_hz) {
            return Err(format!("rate_hz = {}, expected 1..=2000", self.rate_hz));
        }
        let offset = vector("offset", &self.offset, n)?;
        let mut scale = vector("scale", &self.scale, n)?;
        if let Some(j) = (0..n).find(|&j| scale[j] < MIN_SCALE) {
            return Err(format!(
                "scale[{j}] = {:e}, expected >= {MIN_SCALE:e}",
                scale[j]
            ));
        }
        if self.input == InputMode::WindowRelative && self.n_pre + self.n_post == 0 {
            return Err(
                "n_pre = n_post = 0 with input = \"window-relative\": a one-sample window relative to itself is always 0".into(),
            );
        }
        scale[n..].fill(1.0);
        let mut weights = Weights::zeros(n);
        let wf = &self.weights;
        for (i, r) in rows("weights.U", &wf.u, n, n)?.into_iter().enumerate() {
            weights.u[i] = r;
        }
        for (i, r) in rows("weights.W", &wf.w, n, n)?.into_iter().enumerate() {
            weights.w[i] = r;
        }
        weights.b = vector("weights.b", &wf.b, n)?;
        for (i, r) in rows("weights.V", &wf.v, 2, n)?.into_iter().enumerate() {
            weights.v[i] = r;
        }
        let c = vector("weights.c", &wf.c, 2)?;
        weights.c = [c[0], c[1]];
        Ok(Model {
            n_pre: self.n_pre,
            n_post: self.n_post,
            threshold: self.threshold,
            rate_hz: self.rate_hz,
            input: Normalizer {
                mode: self.input,
                offset,
                scale,
            },
            weights,
            provenance: self.provenance,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion::rng::Rng;

    pub(crate) fn example(n: usize) -> Model {
        let mut rng = Rng::new(11);
        Model {
            n_pre: 5,
            n_post: 3,
            threshold: 0.5,
            rate_hz: 250,
            input: Normalizer {
                mode: InputMode::WindowRelative,
                offset: [0.0; MAX_CH],
                scale: std::array::from_fn(|j| if j < n { 0.25 } else { 1.0 }),
            },
            weights: Weights::random(n, &mut rng),
            provenance: Provenance {
                created_by: "test".into(),
                ..Provenance::default()
            },
        }
    }

    #[test]
    fn a_model_survives_its_file_bit_for_bit() {
        for n in [6, 7] {
            let m = example(n);
            let back = Model::parse(&m.to_toml()).unwrap();
            assert_eq!(back, m);
        }
    }

    #[test]
    fn save_is_atomic_and_load_names_the_file() {
        let dir = std::env::temp_dir().join(format!("snapfit-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.toml");
        example(7).save(&path).unwrap();
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, ["m.toml"], "no temporary file left");
        assert_eq!(Model::load(&path).unwrap(), example(7));
        let missing = Model::load(&dir.join("nope.toml")).unwrap_err();
        assert!(missing.to_string().contains("nope.toml"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn refused(edit: impl Fn(&str) -> String) -> String {
        Model::parse(&edit(&example(7).to_toml())).unwrap_err()
    }

    #[test]
    fn bad_files_are_refused_naming_the_field() {
        let e = refused(|t| t.replace("format = \"snapcell-snapfit-rnn\"", "format = \"x\""));
        assert!(e.contains("format"), "{e}");
        let e = refused(|t| t.replace("version = 1", "version = 9"));
        assert!(e.contains("version 9"), "{e}");
        let e = refused(|t| t.replace("channels = 7", "channels = 6"));
        assert!(e.contains("offset has 7 values, expected 6"), "{e}");
        let e = refused(|t| t.replace("n_post = 3", "n_post = 31"));
        assert!(e.contains("n_post = 31"), "{e}");
        let e = refused(|t| t.replace("rate_hz = 250", "rate_hz = 0"));
        assert!(e.contains("rate_hz = 0"), "{e}");
        let e = refused(|t| t.replace("rate_hz = 250\n", ""));
        assert!(e.contains("rate_hz"), "a missing field is named: {e}");
        let e = refused(|t| t.replace("threshold = 0.5", "threshold = 1.5"));
        assert!(e.contains("threshold"), "{e}");
        let e = refused(|t| t.replacen("scale = [0.25", "scale = [-0.25", 1));
        assert!(e.contains("scale[0]"), "{e}");
        let e = refused(|t| t.replacen("scale = [0.25", "scale = [1e-300", 1));
        assert!(e.contains("scale[0] = 1e-300"), "{e}");
        let e = refused(|t| {
            t.replace("n_pre = 5", "n_pre = 0")
                .replace("n_post = 3", "n_post = 0")
        });
        assert!(e.contains("one-sample window"), "{e}");
        let e = refused(|t| t.replace("[weights]", "extra = 1\n[weights]"));
        assert!(e.contains("extra"), "{e}");
        // A NaN weight: name the matrix, row and column.
        let e = refused(|t| {
            let i = t.find("U = [[").unwrap() + 6;
            let j = t[i..].find(',').unwrap() + i;
            format!("{}nan{}", &t[..i], &t[j..])
        });
        assert!(e.contains("weights.U[0][0] is NaN"), "{e}");
        let e = refused(|t| t.replace("c = [", "c = [1.0, "));
        assert!(e.contains("weights.c has 3 values"), "{e}");
        let e = refused(|t| t[..t.len() / 2].to_owned());
        assert!(!e.is_empty());
    }

    #[test]
    fn window_relative_input_ignores_a_constant_load() {
        let m = example(7);
        let win: Vec<Vector> = (0..m.window())
            .map(|t| std::array::from_fn(|j| (t * j) as f64 * 0.01))
            .collect();
        let shifted: Vec<Vector> = win.iter().map(|x| x.map(|v| v + 12.0)).collect();
        assert!((m.probability(win) - m.probability(shifted)).abs() < 1e-12);
    }
}
