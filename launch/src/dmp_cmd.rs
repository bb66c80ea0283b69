//! `snapcell dmp ...`: the DMP library from the command line (issue 8,
//! items 3–6). Every bad input is exit status 2 with a message naming the
//! file, row and column (or field); nothing is stored then.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use motion::csv;
use motion::dmp::{Dmp, DmpParams};
use motion::file::DmpFile;
use motion::library::{Ancestor, EntryKind, Library, LibraryError};

use crate::cli::{CorrectArgs, DmpCmd, FitArgs, FromRunArgs, LibraryArgs, RolloutArgs};

/// Why a command failed: a bad input (exit 2) or anything else (exit 1).
enum Fail {
    Input(String),
    Other(String),
}

impl From<LibraryError> for Fail {
    fn from(e: LibraryError) -> Self {
        match e {
            LibraryError::Io { .. } => Fail::Other(e.to_string()),
            _ => Fail::Input(e.to_string()),
        }
    }
}

impl From<csv::CsvError> for Fail {
    fn from(e: csv::CsvError) -> Self {
        Fail::Input(e.to_string())
    }
}

/// Runs a `snapcell dmp` command.
pub fn run(cmd: DmpCmd) -> ExitCode {
    let r = match cmd {
        DmpCmd::Fit(a) => fit(a),
        DmpCmd::Rollout(a) => rollout(a),
        DmpCmd::List { lib, json } => list(&lib, json),
        DmpCmd::Show { name, lib, json } => show(&name, &lib, json),
        DmpCmd::Rm { name, lib } => rm(&name, &lib),
        DmpCmd::FromRun(a) => from_run(a),
        DmpCmd::Correct(a) => correct(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail::Input(m)) => crate::usage(&m),
        Err(Fail::Other(m)) => crate::fail(&m),
    }
}

/// The library the arguments name (see [`LibraryArgs`]), opened.
fn open_library(a: &LibraryArgs) -> Result<Library, Fail> {
    let config_dir = match &a.config {
        Some(p) => {
            runtime::config::CellConfig::load(p)
                .map_err(|e| Fail::Input(e.to_string()))?
                .library
                .dir
        }
        None => None,
    };
    let dir = motion::library::resolve_dir(a.library.as_deref(), config_dir.as_deref())?;
    Ok(Library::open(&dir)?)
}

fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    motion::file::rfc3339_utc(secs)
}

/// A name the library would take: valid and free (checked before any work).
fn free_name(lib: &Library, name: &str) -> Result<(), Fail> {
    motion::library::check_name(name)?;
    if lib.contains(name) {
        return Err(LibraryError::Exists {
            name: name.into(),
            path: lib.entry_path(name),
        }
        .into());
    }
    Ok(())
}

/// Fits a DMP to `traj` (read from `path`) with `n_basis`; also returns the
/// largest deviation of its rollout from the trajectory (rad).
fn fit_traj(traj: &csv::Trajectory, path: &Path, n_basis: u16) -> Result<(Dmp, f64), Fail> {
    traj.require_rows(path, 3, "to fit a DMP (two finite differences)")?;
    let params = DmpParams {
        n_basis: n_basis as usize,
        ..DmpParams::default()
    };
    let dmp = Dmp::fit(&traj.rows, traj.dims(), motion::DT, params)
        .map_err(|e| Fail::Input(format!("{}: {e}", path.display())))?;
    let d = traj.dims();
    let roll = dmp.rollout(traj.n_rows(), motion::DT);
    let mut worst = 0.0f64;
    for (k, s) in roll.iter().enumerate() {
        for j in 0..d {
            worst = worst.max((s.y[j] - traj.rows[k * d + j]).abs());
        }
    }
    Ok((dmp, worst))
}

fn fit(a: FitArgs) -> Result<(), Fail> {
    let lib = open_library(&a.lib)?;
    free_name(&lib, &a.name)?;
    let from_file = a.demo.contains('/') || a.demo.ends_with(".csv");
    let (traj, path, demos) = if from_file {
        let p = PathBuf::from(&a.demo);
        (csv::load(&p)?, p, Vec::new())
    } else {
        let d = lib.demonstration(&a.demo)?;
        let p = lib.entry_path(&a.demo).join(motion::library::DEMO_CSV);
        (d.trajectory(), p, vec![a.demo.clone()])
    };
    let (dmp, worst) = fit_traj(&traj, &path, a.basis)?;
    let description = a.description.clone().unwrap_or_else(|| {
        format!(
            "fitted to {} ({} rows, columns {})",
            if from_file {
                path.display().to_string()
            } else {
                format!("demonstration '{}'", a.demo)
            },
            traj.n_rows(),
            traj.columns.join(",")
        )
    });
    let mut file = DmpFile::from_dmp(&dmp, &a.name, description, now_rfc3339(), None);
    file.demonstrations = demos;
    let stored = lib.save_dmp(&a.name, &file)?;
    println!(
        "stored '{}' ({}): {} joints, {} basis functions, tau {:.3} s; its rollout is within {:.2e} of the demonstration",
        a.name,
        stored.display(),
        dmp.n_joints(),
        a.basis,
        dmp.tau(),
        worst
    );
    Ok(())
}

fn rollout(a: RolloutArgs) -> Result<(), Fail> {
    let lib = open_library(&a.lib)?;
    let f = lib.dmp(&a.name)?;
    let dmp = f
        .to_dmp()
        .map_err(|e| Fail::Input(format!("{}: {e}", lib.dmp_path(&a.name).display())))?;
    let steps = a
        .steps
        .map_or_else(
            || (3.0 * dmp.tau() / motion::DT).round() as usize,
            |s| s as usize,
        )
        .max(1);
    let n = dmp.n_joints();
    let mut rows = Vec::with_capacity(steps * n);
    for s in dmp.rollout(steps, motion::DT) {
        rows.extend_from_slice(&s.y[..n]);
    }
    csv::write(&a.out, &csv::Trajectory::with_default_names(n, rows)).map_err(|e| {
        if matches!(e.problem, csv::CsvProblem::Io { .. }) {
            Fail::Other(e.to_string())
        } else {
            Fail::Input(e.to_string())
        }
    })?;
    println!(
        "wrote {} rows of '{}' ({} joints) to {}",
        steps,
        a.name,
        n,
        a.out.display()
    );
    Ok(())
}

fn list(a: &LibraryArgs, json: bool) -> Result<(), Fail> {
    let lib = open_library(a)?;
    let entries = lib.list()?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&entries).expect("summaries serialise")
        );
        return Ok(());
    }
    if entries.is_empty() {
        println!("(no entries in {})", lib.dir().display());
        return Ok(());
    }
    println!(
        "{:<24} {:<13} {:>6} {:>7} {:<20} {:<16} DESCRIPTION",
        "NAME", "KIND", "JOINTS", "ROWS", "CREATED", "PARENT"
    );
    for e in &entries {
        let desc = e.problem.as_deref().unwrap_or(&e.description);
        println!(
            "{:<24} {:<13} {:>6} {:>7} {:<20} {:<16} {}",
            e.name,
            e.kind.to_string(),
            e.dims,
            e.rows.map_or("-".to_string(), |r| r.to_string()),
            e.created_at,
            e.parent.as_deref().unwrap_or("-"),
            desc.lines().next().unwrap_or("")
        );
    }
    Ok(())
}

fn ancestor_json(a: &Ancestor) -> serde_json::Value {
    match a {
        Ancestor::Present(f) => serde_json::json!({
            "name": f.name, "state": "present", "created_at": f.created_at,
            "description": f.description, "lambda": f.lambda, "retained_until": f.retained_until,
        }),
        Ancestor::Missing(n) => serde_json::json!({ "name": n, "state": "missing" }),
        Ancestor::Unreadable(n, why) => {
            serde_json::json!({ "name": n, "state": "unreadable", "problem": why })
        }
        Ancestor::Cycle(n) => serde_json::json!({ "name": n, "state": "cycle" }),
    }
}

fn show(name: &str, a: &LibraryArgs, json: bool) -> Result<(), Fail> {
    let lib = open_library(a)?;
    let summary = lib.summary(name);
    match summary.kind {
        EntryKind::Dmp => show_dmp(&lib, name, json),
        EntryKind::Demonstration => {
            let d = lib.demonstration(name)?;
            if json {
                let v = serde_json::json!({
                    "name": d.name, "kind": "demonstration", "path": lib.entry_path(name),
                    "dims": d.dims, "rows": d.n_rows(), "mark_row": d.mark_row,
                    "created_at": d.created_at, "source": d.source,
                });
                println!("{}", serde_json::to_string_pretty(&v).expect("serialises"));
            } else {
                println!(
                    "demonstration '{}' ({})",
                    d.name,
                    lib.entry_path(name).display()
                );
                println!("  joints      {}", d.dims);
                println!(
                    "  rows        {} ({:.3} s at 4 ms)",
                    d.n_rows(),
                    d.n_rows() as f64 * motion::DT
                );
                println!(
                    "  mark row    {}",
                    d.mark_row.map_or("none".to_string(), |m| m.to_string())
                );
                println!("  created_at  {}", d.created_at);
                println!("  source      {}", d.source);
            }
            Ok(())
        }
        EntryKind::Unreadable => Err(Fail::Input(summary.problem.unwrap_or_default())),
    }
}

fn show_dmp(lib: &Library, name: &str, json: bool) -> Result<(), Fail> {
    let f = lib.dmp(name)?;
    let lineage = lib.lineage(name)?;
    let demos: Vec<serde_json::Value> = f
        .demonstrations
        .iter()
        .map(|d| match lib.demonstration(d) {
            Ok(x) => serde_json::json!({ "name": d, "state": "present", "rows": x.n_rows(), "mark_row": x.mark_row, "source": x.source }),
            Err(LibraryError::NotFound { .. }) => serde_json::json!({ "name": d, "state": "missing" }),
            Err(e) => serde_json::json!({ "name": d, "state": "unreadable", "problem": e.to_string() }),
        })
        .collect();
    if json {
        let v = serde_json::json!({
            "name": name, "kind": "dmp", "path": lib.dmp_path(name),
            "dmp": f,
            "lineage": lineage.iter().map(ancestor_json).collect::<Vec<_>>(),
            "demonstrations": demos,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("serialises"));
        return Ok(());
    }
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("dmp '{}' ({})", name, lib.dmp_path(name).display());
    println!("  schema      {}", f.schema_version);
    println!("  created_at  {}", f.created_at);
    println!("  description {}", f.description);
    println!("  joints      {}", f.joints);
    println!(
        "  tau         {:.4} s (a rollout of {} rows)",
        f.tau,
        (3.0 * f.tau / motion::DT).round()
    );
    println!("  start       [{}]", fmt(&f.start));
    println!("  goal        [{}]", fmt(&f.goal));
    println!(
        "  params      alpha_z {} beta_z {} alpha_x {} n_basis {}",
        f.params.alpha_z, f.params.beta_z, f.params.alpha_x, f.params.n_basis
    );
    println!(
        "  lambda      {}",
        f.lambda.map_or("-".to_string(), |l| l.to_string())
    );
    println!(
        "  M           {}",
        f.retained_until.map_or("-".to_string(), |m| format!(
            "{m} (rows of the deficient trajectory retained)"
        ))
    );
    if demos.is_empty() {
        println!("  demonstrations -");
    } else {
        println!("  demonstrations");
        for d in &demos {
            let n = d["name"].as_str().unwrap_or("");
            match d["state"].as_str() {
                Some("present") => {
                    println!("    {n}: {} rows, mark row {}", d["rows"], d["mark_row"])
                }
                Some("missing") => println!("    {n}: gone (not in the library)"),
                _ => println!(
                    "    {n}: unreadable: {}",
                    d["problem"].as_str().unwrap_or("")
                ),
            }
        }
    }
    match f.parent {
        None => println!("  parent      - (an original)"),
        Some(_) => {
            println!("  history (parent chain, nearest first)");
            for a in &lineage {
                match a {
                    Ancestor::Present(p) => println!(
                        "    {} (created {}{}{}): {}",
                        p.name,
                        p.created_at,
                        p.lambda.map_or(String::new(), |l| format!(", lambda {l}")),
                        p.retained_until
                            .map_or(String::new(), |m| format!(", M {m}")),
                        p.description
                    ),
                    Ancestor::Missing(n) => {
                        println!("    {n}: the parent is gone (removed from the library)")
                    }
                    Ancestor::Unreadable(n, why) => println!("    {n}: unreadable: {why}"),
                    Ancestor::Cycle(n) => println!("    {n}: (again: the chain loops)"),
                }
            }
        }
    }
    Ok(())
}

fn rm(name: &str, a: &LibraryArgs) -> Result<(), Fail> {
    let lib = open_library(a)?;
    let children: Vec<String> = lib
        .list()?
        .into_iter()
        .filter(|e| e.parent.as_deref() == Some(name))
        .map(|e| e.name)
        .collect();
    lib.remove(name)?;
    println!("removed '{name}' from {}", lib.dir().display());
    if !children.is_empty() {
        println!(
            "note: {} named it as parent; `snapcell dmp show` now says their parent is gone",
            children.join(", ")
        );
    }
    Ok(())
}

fn from_run(a: FromRunArgs) -> Result<(), Fail> {
    let lib = open_library(&a.lib)?;
    free_name(&lib, &a.name)?;
    if let Some(p) = &a.parent {
        lib.dmp(p)?;
    }
    let run = crate::from_run::read(&a.run, a.from, a.to).map_err(|e| Fail::Input(e.0))?;
    let (dmp, worst) = fit_traj(&run.traj, &a.run, a.basis)?;
    let parent = a.parent.clone().or_else(|| match run.ran.as_slice() {
        [one] => lib.entry_of(one),
        _ => None,
    });
    let ran = if run.ran.is_empty() {
        String::new()
    } else {
        format!(
            "; the DMP that ran: {}",
            run.ran
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let description = a.description.clone().unwrap_or_else(|| {
        format!(
            "the path the arm took, from {}, {:.3}..{:.3} s ({} rows){ran}",
            run.what,
            run.span.0,
            run.span.1,
            run.traj.n_rows()
        )
    });
    let file = DmpFile::from_dmp(&dmp, &a.name, description, now_rfc3339(), parent.clone());
    let stored = lib.save_dmp(&a.name, &file)?;
    println!(
        "stored '{}' ({}): {} joints from {} rows ({:.3}..{:.3} s), parent {}; its rollout is within {:.2e} of the path taken",
        a.name,
        stored.display(),
        dmp.n_joints(),
        run.traj.n_rows(),
        run.span.0,
        run.span.1,
        parent.as_deref().unwrap_or("none"),
        worst
    );
    Ok(())
}

/// A trajectory named on the command line: a CSV file, or a library
/// demonstration (then also its name and mark).
struct Named {
    traj: csv::Trajectory,
    path: PathBuf,
    entry: Option<String>,
    mark: Option<usize>,
}

fn trajectory_arg(lib: &Library, arg: &str) -> Result<Named, Fail> {
    if arg.contains('/') || arg.ends_with(".csv") {
        let path = PathBuf::from(arg);
        return Ok(Named {
            traj: csv::load(&path)?,
            path,
            entry: None,
            mark: None,
        });
    }
    let d = lib.demonstration(arg)?;
    Ok(Named {
        traj: d.trajectory(),
        path: lib.entry_path(arg).join(motion::library::DEMO_CSV),
        entry: Some(arg.to_string()),
        mark: d.mark_row,
    })
}

fn correct(a: CorrectArgs) -> Result<(), Fail> {
    let lib = open_library(&a.lib)?;
    if let Some(name) = &a.name {
        free_name(&lib, name)?;
    }
    if let Some(parent) = &a.parent {
        lib.dmp(parent)?;
    }
    let d = trajectory_arg(&lib, &a.deficient)?;
    let c = trajectory_arg(&lib, &a.corrective)?;
    if d.traj.columns != c.traj.columns {
        return Err(Fail::Input(format!(
            "{} has columns {} but {} has {}: the trajectories must have the same columns",
            d.path.display(),
            d.traj.columns.join(","),
            c.path.display(),
            c.traj.columns.join(",")
        )));
    }
    let split = match (a.split, c.mark) {
        (Some(s), _) => s,
        (None, Some(m)) => m,
        (None, None) => {
            return Err(Fail::Input(format!(
                "--split ROW is needed: {} has no mark",
                c.path.display()
            )));
        }
    };
    let solver = match a.solver.as_str() {
        "fast" => correction::Solver::Fast,
        "clarabel" => correction::Solver::Clarabel,
        _ => correction::Solver::Auto,
    };
    let dims = d.traj.dims();
    let problem = correction::Problem {
        dims,
        deficient: &d.traj.rows,
        corrective: &c.traj.rows,
        split,
        lambda: a.lambda,
        retain_until: a.retain_until,
    };
    let outcome = correction::correct(&problem, solver).map_err(|e| {
        let e = e.to_string();
        // The core names its inputs "deficient" and "corrective": say which files.
        Fail::Input(format!(
            "{e} (deficient = {}, corrective = {})",
            d.path.display(),
            c.path.display()
        ))
    })?;
    let merged = csv::Trajectory {
        columns: d.traj.columns.clone(),
        rows: outcome.merged.clone(),
    };
    // Fit (and check) the DMP before anything is written.
    let fitted = match &a.name {
        Some(_) => Some(
            correction::fit_merged(&outcome.merged, dims, motion::DT)
                .map_err(|e| Fail::Input(e.to_string()))?,
        ),
        None => None,
    };
    csv::write(&a.out, &merged)?;
    let r = &outcome.report;
    if let Some(j) = &a.json {
        let text = serde_json::to_string_pretty(r).map_err(|e| Fail::Other(e.to_string()))?;
        supervisor::report::write_atomic(j, text.as_bytes())
            .map_err(|e| Fail::Other(format!("cannot write {}: {e}", j.display())))?;
    }
    println!(
        "kept {} of {} deficient rows (M), then {} corrective rows from row {split}: {} rows to {}; {} in {:.3} ms, deviation {:.4}, second difference {:.3e}, end residuals {:.1e} / {:.1e}",
        r.retained_until,
        d.traj.n_rows(),
        c.traj.n_rows() - split,
        merged.n_rows(),
        a.out.display(),
        r.solver,
        r.solve_ms,
        r.deviation,
        r.second_difference,
        r.end_point_residual,
        r.end_direction_residual
    );
    if let (Some(name), Some(dmp)) = (&a.name, fitted) {
        let description = a.description.clone().unwrap_or_else(|| {
            format!(
                "corrected: {} rows of {} kept, corrective part of {} from row {split}, lambda {}",
                r.retained_until,
                d.path.display(),
                c.path.display(),
                a.lambda
            )
        });
        let history = correction::History {
            description,
            created_at: now_rfc3339(),
            parent: a.parent.clone(),
            demonstrations: [d.entry, c.entry].into_iter().flatten().collect(),
        };
        let file = correction::corrected_file(&dmp, r, name, history);
        let stored = lib.save_dmp(name, &file)?;
        println!("stored '{name}' ({})", stored.display());
    }
    Ok(())
}
