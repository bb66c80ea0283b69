//! The two-panel figure of a run (Paper II of Karlsson's thesis,
//! "two-degree-of-freedom control with temporal coupling"): positions on
//! top (measured arm position, coupled DMP reference, unperturbed DMP),
//! accelerations below (commanded, coupled reference, unperturbed).
//!
//! The figure is an SVG drawn with `plotters`; text is emitted as SVG
//! `<text>`, so no font files are needed. The file is written atomically:
//! the whole SVG is built in memory, written to a temporary file in the
//! same directory and then renamed over `path`.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use motion::paper2::Row;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// There was nothing to plot.
    #[error("no rows to plot")]
    NoRows,
    /// A value was NaN or infinite.
    #[error("non-finite value {value} in column {column} at row {row}")]
    NonFinite {
        /// The column's name, as in [`Row`] (`t`, `y_a`, ..., `ydd_u`).
        column: &'static str,
        /// The index of the row in the slice given.
        row: usize,
        /// The offending value.
        value: f64,
    },
    /// `plotters` failed while drawing into memory.
    #[error("drawing the figure failed: {0}")]
    Draw(String),
    /// The file could not be written (or renamed into place).
    #[error("could not write {}: {source}", path.display())]
    Write {
        /// The path that could not be written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Legend labels of the position panel, in the order y_a, y_c, y_u.
pub const POSITION_LABELS: [&str; 3] = [
    "y_a (measured)",
    "y_c (coupled reference)",
    "y_u (unperturbed DMP)",
];

/// Legend labels of the acceleration panel, in the order ÿ_r, ÿ_c, ÿ_u.
pub const ACCELERATION_LABELS: [&str; 3] = [
    "ÿ_r (commanded)",
    "ÿ_c (coupled reference)",
    "ÿ_u (unperturbed DMP)",
];

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 700;
const FONT: &str = "sans-serif";

/// Colours of the three series of each panel: measured/commanded,
/// coupled reference, unperturbed.
const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180), // blue
    RGBColor(214, 39, 40),  // red
    RGBColor(44, 160, 44),  // green
];

/// Draws the figure as SVG at `path` (written atomically: temp file in the
/// same directory, then rename), with `title` on top.
pub fn plot_run(rows: &[Row], title: &str, path: &Path) -> Result<(), PlotError> {
    validate(rows)?;
    let svg = render(rows, title)?;
    write_atomically(path, svg.as_bytes())
}

fn columns(r: &Row) -> [(&'static str, f64); 7] {
    [
        ("t", r.t),
        ("y_a", r.y_a),
        ("y_c", r.y_c),
        ("y_u", r.y_u),
        ("ydd_r", r.ydd_r),
        ("ydd_c", r.ydd_c),
        ("ydd_u", r.ydd_u),
    ]
}

fn validate(rows: &[Row]) -> Result<(), PlotError> {
    if rows.is_empty() {
        return Err(PlotError::NoRows);
    }
    for (row, r) in rows.iter().enumerate() {
        for (column, value) in columns(r) {
            if !value.is_finite() {
                return Err(PlotError::NonFinite { column, row, value });
            }
        }
    }
    Ok(())
}

/// The smallest and largest of `values`, widened by a small margin; a
/// degenerate (constant) range is opened up so the axis stays drawable.
fn padded_range(values: impl Iterator<Item = f64>, margin: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let span = hi - lo;
    if span <= f64::EPSILON * lo.abs().max(hi.abs()).max(1.0) {
        let half = (lo.abs() * 0.1).max(1.0);
        return (lo - half, hi + half);
    }
    (lo - span * margin, hi + span * margin)
}

/// The corner of the panel where the legend hides the fewest samples: the
/// legend box is taken as the outer 40 % of the time axis and 30 % of the
/// value axis. Ties go to upper right, upper left, lower right, lower left.
fn legend_corner(
    rows: &[Row],
    series: &[fn(&Row) -> f64; 3],
    t_range: (f64, f64),
    y_range: (f64, f64),
) -> SeriesLabelPosition {
    let (t_span, y_span) = (t_range.1 - t_range.0, y_range.1 - y_range.0);
    // (right?, upper?) in tie-break order.
    let corners = [(true, true), (false, true), (true, false), (false, false)];
    let mut counts = [0usize; 4];
    for r in rows {
        let ft = (r.t - t_range.0) / t_span;
        for f in series {
            let fy = (f(r) - y_range.0) / y_span;
            for (count, &(right, upper)) in counts.iter_mut().zip(&corners) {
                let in_t = if right { ft >= 0.6 } else { ft <= 0.4 };
                let in_y = if upper { fy >= 0.7 } else { fy <= 0.3 };
                if in_t && in_y {
                    *count += 1;
                }
            }
        }
    }
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    match corners[best] {
        (true, true) => SeriesLabelPosition::UpperRight,
        (false, true) => SeriesLabelPosition::UpperLeft,
        (true, false) => SeriesLabelPosition::LowerRight,
        (false, false) => SeriesLabelPosition::LowerLeft,
    }
}

/// Tick labels with as many decimals as the tick spacing (about a tenth of
/// `span`) needs, and never a "-0.0".
fn tick_label(v: f64, span: f64) -> String {
    let step = span / 10.0;
    let decimals = if step > 0.0 {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s.trim_start_matches(['-', '0', '.']).is_empty() {
        s[1..].to_string()
    } else {
        s
    }
}

fn draw_err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> PlotError {
    PlotError::Draw(e.to_string())
}

fn render(rows: &[Row], title: &str) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let body = root
            .titled(title, (FONT, 26).into_font())
            .map_err(draw_err)?;
        let panels = body.split_evenly((2, 1));

        let t_range = padded_range(rows.iter().map(|r| r.t), 0.0);
        let pos: [fn(&Row) -> f64; 3] = [|r| r.y_a, |r| r.y_c, |r| r.y_u];
        let acc: [fn(&Row) -> f64; 3] = [|r| r.ydd_r, |r| r.ydd_c, |r| r.ydd_u];

        panel(
            &panels[0],
            rows,
            t_range,
            "position [m or rad]",
            &pos,
            &POSITION_LABELS,
        )?;
        panel(
            &panels[1],
            rows,
            t_range,
            "acceleration [m/s² or rad/s²]",
            &acc,
            &ACCELERATION_LABELS,
        )?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    rows: &[Row],
    t_range: (f64, f64),
    y_label: &str,
    series: &[fn(&Row) -> f64; 3],
    labels: &[&str; 3],
) -> Result<(), PlotError> {
    let y_range = padded_range(
        rows.iter().flat_map(|r| series.iter().map(move |f| f(r))),
        0.05,
    );
    let corner = legend_corner(rows, series, t_range, y_range);
    let t_fmt = |v: &f64| tick_label(*v, t_range.1 - t_range.0);
    let y_fmt = |v: &f64| tick_label(*v, y_range.1 - y_range.0);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(t_range.0..t_range.1, y_range.0..y_range.1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_label)
        .x_label_formatter(&t_fmt)
        .y_label_formatter(&y_fmt)
        .axis_desc_style((FONT, 18))
        .label_style((FONT, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;

    for ((f, label), colour) in series.iter().zip(labels).zip(COLOURS) {
        let style = colour.stroke_width(2);
        chart
            .draw_series(LineSeries::new(rows.iter().map(|r| (r.t, f(r))), style))
            .map_err(draw_err)?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    chart
        .configure_series_labels()
        .position(corner)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    let werr = |source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    };
    let name = path.file_name().ok_or_else(|| {
        werr(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the path names no file",
        ))
    })?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}-{}",
        name.to_string_lossy(),
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)
    })();
    if let Err(source) = result {
        let _ = fs::remove_file(&tmp);
        return Err(werr(source));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_path(tag: &str) -> PathBuf {
        static N: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        std::env::temp_dir().join(format!(
            "snapcell-plot-{tag}-{}-{nanos}-{}.svg",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ))
    }

    /// A synthetic run: sines, with a commanded-acceleration spike.
    fn synthetic(n: usize) -> Vec<Row> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.01;
                let w = 2.0;
                let y_u = 0.5 * (w * t).sin();
                let lag = if (1.5..2.5).contains(&t) { 0.3 } else { 0.0 };
                let y_c = 0.5 * (w * (t - lag)).sin();
                let y_a = y_c + 0.02 * (13.0 * t).sin();
                let ydd_u = -w * w * y_u;
                let ydd_c = -0.5 * w * w * (w * (t - lag)).sin();
                let ydd_r = ydd_c + if i == n / 3 { 250.0 } else { 0.0 };
                Row {
                    t,
                    y_a,
                    y_c,
                    y_u,
                    ydd_r,
                    ydd_c,
                    ydd_u,
                    ..Row::default()
                }
            })
            .collect()
    }

    fn leftovers(path: &Path) -> Vec<PathBuf> {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        fs::read_dir(path.parent().unwrap())
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.file_name().unwrap().to_string_lossy().contains(&name))
            .collect()
    }

    #[test]
    fn plot_draws_an_svg_with_legends_and_axes() {
        let path = temp_path("ok");
        plot_run(&synthetic(500), "Synthetic run & joint 1", &path).unwrap();
        let svg = fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        assert!(svg.contains("width=\"1000\"") && svg.contains("height=\"700\""));
        for label in POSITION_LABELS.iter().chain(&ACCELERATION_LABELS) {
            assert!(svg.contains(label), "missing legend label {label}");
        }
        for needle in ["y_a", "y_c", "y_u", "ÿ_r", "ÿ_c", "ÿ_u"] {
            assert!(svg.contains(needle), "missing {needle}");
        }
        for axis in [
            "t [s]",
            "position [m or rad]",
            "acceleration [m/s² or rad/s²]",
        ] {
            assert!(svg.contains(axis), "missing axis label {axis}");
        }
        assert!(svg.contains("Synthetic run &amp; joint 1"));
        assert!(svg.matches("<polyline").count() >= 6);
        // Only the final file is left, no temp file.
        assert_eq!(leftovers(&path), vec![path.clone()]);
        fs::remove_file(&path).unwrap();
    }

    #[test]
    fn nan_is_refused_naming_column_and_row_and_writes_nothing() {
        let path = temp_path("nan");
        let mut rows = synthetic(100);
        rows[42].ydd_c = f64::NAN;
        let err = plot_run(&rows, "nan", &path).unwrap_err();
        match &err {
            PlotError::NonFinite { column, row, .. } => {
                assert_eq!(*column, "ydd_c");
                assert_eq!(*row, 42);
            }
            other => panic!("wrong error {other:?}"),
        }
        let msg = err.to_string();
        assert!(msg.contains("ydd_c") && msg.contains("42"), "{msg}");
        assert!(!path.exists());
        assert!(leftovers(&path).is_empty());

        rows[42].ydd_c = 0.0;
        rows[7].t = f64::INFINITY;
        let err = plot_run(&rows, "inf", &path).unwrap_err();
        assert!(matches!(
            err,
            PlotError::NonFinite {
                column: "t",
                row: 7,
                ..
            }
        ));
        assert!(!path.exists());
    }

    #[test]
    fn empty_rows_are_refused() {
        let path = temp_path("empty");
        let err = plot_run(&[], "empty", &path).unwrap_err();
        assert!(matches!(err, PlotError::NoRows), "{err:?}");
        assert!(!path.exists());
    }

    #[test]
    fn a_single_constant_row_still_draws() {
        let path = temp_path("one");
        let row = Row {
            t: 1.0,
            y_a: 0.2,
            y_c: 0.2,
            y_u: 0.2,
            ydd_r: 0.0,
            ydd_c: 0.0,
            ydd_u: 0.0,
            ..Row::default()
        };
        plot_run(&[row], "one row", &path).unwrap();
        assert!(fs::read_to_string(&path).unwrap().starts_with("<svg"));
        fs::remove_file(&path).unwrap();
    }

    #[test]
    fn an_unwritable_path_is_named_in_the_error() {
        let dir = temp_path("nodir");
        let path = dir.join("figure.svg");
        let err = plot_run(&synthetic(10), "x", &path).unwrap_err();
        assert!(matches!(err, PlotError::Write { .. }), "{err:?}");
        assert!(err.to_string().contains(&*path.to_string_lossy()));
    }

    #[test]
    fn tick_labels_have_no_negative_zero() {
        assert_eq!(tick_label(-0.0000001, 1.0), "0.0");
        assert_eq!(tick_label(-0.25, 1.0), "-0.2");
        assert_eq!(tick_label(0.25, 0.1), "0.25");
        assert_eq!(tick_label(250.0, 260.0), "250");
    }

    #[test]
    fn the_legend_goes_where_the_data_is_not() {
        // A rising ramp leaves the upper left and lower right free.
        let rows: Vec<Row> = (0..100)
            .map(|i| {
                let v = i as f64 / 99.0;
                Row {
                    t: v,
                    y_a: v,
                    y_c: v,
                    y_u: v,
                    ydd_r: 0.0,
                    ydd_c: 0.0,
                    ydd_u: 0.0,
                    ..Row::default()
                }
            })
            .collect();
        let pos: [fn(&Row) -> f64; 3] = [|r| r.y_a, |r| r.y_c, |r| r.y_u];
        assert!(matches!(
            legend_corner(&rows, &pos, (0.0, 1.0), (0.0, 1.0)),
            SeriesLabelPosition::UpperLeft
        ));
    }

    #[test]
    fn the_y_range_covers_a_spike() {
        let (lo, hi) = padded_range([-2.0, 2.0, 250.0].into_iter(), 0.05);
        assert!(lo < -2.0 && hi > 250.0 && hi < 270.0);
    }

    #[test]
    #[ignore = "writes /tmp/plot-example.svg for a person to look at"]
    fn example_figure() {
        plot_run(
            &synthetic(500),
            "Two-degree-of-freedom control with temporal coupling (synthetic, joint 1)",
            Path::new("/tmp/plot-example.svg"),
        )
        .unwrap();
    }
}
